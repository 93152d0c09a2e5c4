"""Environments: gymnasium envs registered as `hrirobust/NAME-vN`, with named feature vectors."""
