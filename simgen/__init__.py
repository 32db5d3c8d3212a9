"""simgen: declarative scenarios (TOML) -> synthetic stereo + IMU datasets with ground truth.

``simgen.generate.generate(scenario, seed)`` returns a :class:`visslam.io.dataset.Dataset`
in the course's conventions; ``simgen.cli`` writes it as a course npz file.
"""
