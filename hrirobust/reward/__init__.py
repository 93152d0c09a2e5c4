"""Learned rewards: Bradley-Terry fit, evaluation (accuracy, EPIC, KL, saliency)."""
