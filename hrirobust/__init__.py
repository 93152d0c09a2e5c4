"""hrirobust: a command-line toolkit for safe, robust human-AI systems."""

__version__ = "0.1.0"
