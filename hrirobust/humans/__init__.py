"""Simulated humans: co-optimised populations (thesis §5.4) and partners loaded from artifacts."""

POPULATION_KIND = "human-population"
"""Artifact kind of a population (`human-cooptimize --out`); here so readers need not import torch."""
