"""Stable primitives shared by every system: errors, artifacts, config, recipes, executors."""
