"""Preference data: simulated teachers, datasets, generation."""
