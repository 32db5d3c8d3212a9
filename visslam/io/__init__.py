"""File formats: the course's npz datasets (formats A and B) and their summaries."""
