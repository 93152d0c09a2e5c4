"""Behaviour cloning: as an auxiliary PPO loss towards an expert (PALM's L_BC), and offline.

`bc_aux_loss(expert)` returns a callable for `train_ppo(aux_loss=...)`: on every minibatch it
queries the expert on the minibatch's raw observations and adds `weight` times the negative log
likelihood (or squared error of the mean) of the expert's actions under the learner.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from hrirobust.core.nets import train_epoch
from hrirobust.rl.policies import Policy


def bc_loss(policy: Policy, x: torch.Tensor, expert_actions: torch.Tensor, kind: str = "nll") -> torch.Tensor:
    """Mean BC loss of `policy` on normalised observations `x` towards `expert_actions`."""
    if kind == "mse" and not policy.discrete:
        return (policy.actor(x) - expert_actions).square().sum(-1).mean()
    logp, _, _ = policy.evaluate(x, expert_actions)
    return -logp.mean()


def bc_aux_loss(expert: Policy, weight: float = 1.0, kind: str = "nll") -> Callable[[Policy, dict], torch.Tensor]:
    """An auxiliary loss for `train_ppo`: `weight` * BC loss towards `expert`'s greedy actions
    (a `Policy`, or a scripted controller, `hrirobust.rl.scripted`, whose actions are its own)."""
    from hrirobust.rl.scripted import is_scripted

    if kind not in ("nll", "mse"):
        raise ValueError(f"kind {kind!r} is not nll or mse")

    def aux(policy: Policy, batch: dict) -> torch.Tensor:
        with torch.no_grad():
            if is_scripted(expert):
                target = torch.from_numpy(expert.act(torch.as_tensor(batch["raw_obs"]).numpy()))
            else:
                target = expert.mode(expert.norm_obs(batch["raw_obs"]))
                if not expert.discrete:
                    target = torch.maximum(torch.minimum(target, expert.act_high), expert.act_low)
        return weight * bc_loss(policy, batch["obs"], target, kind)

    return aux


def fit_bc(policy: Policy, obs: np.ndarray, actions: np.ndarray, rng: np.random.Generator, epochs: int = 20,
           batch_size: int = 256, lr: float = 1e-3, kind: str = "nll") -> list[float]:
    """Offline behaviour cloning on (obs (n, obs_dim), actions) pairs; returns the loss per epoch.

    The policy's observation statistics are set from `obs` first.
    """
    policy.update_obs_stats(obs)
    x_all = policy.norm_obs(obs)
    a_all = torch.as_tensor(actions, dtype=torch.long if policy.discrete else torch.float32)
    if policy.discrete:
        a_all = a_all.reshape(-1)
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    losses = []
    n = len(x_all)
    policy.train()
    for _ in range(epochs):
        losses.append(train_epoch(torch.from_numpy(rng.permutation(n)), batch_size,
                                  lambda idx: bc_loss(policy, x_all[idx], a_all[idx], kind), opt))
    policy.eval()
    return losses
