"""Thin command line over the library: each command calls library functions."""
