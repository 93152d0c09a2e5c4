"""Reinforcement learning: batched PPO, MLP policies, rollouts and behaviour cloning."""
