"""Simulated humans: co-optimised populations (thesis ch. 5 and 6)."""
