"""PNG figures (matplotlib, no display needed): errors, consistency, maps."""
