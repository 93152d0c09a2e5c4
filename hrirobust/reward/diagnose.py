"""The analyses behind `reward-eval`, over artifacts: accuracy, EPIC, KL, saliency, returns.

Data sources are artifact paths of three kinds, told apart by their manifest: "trajectories"
(used as they are), "preferences" (their training trajectories: the reward-learning
distribution) and "policy" (rolled out for `episodes` episodes: e.g. the RL distribution).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hrirobust.core.artifacts import load_artifact
from hrirobust.core.errors import UsageError
from hrirobust.core.trajectories import Trajectories
from hrirobust.reward import evaluate as ev
from hrirobust.reward.fit import evaluate_pairs
from hrirobust.reward.model import LoadedReward

MODES = ("accuracy", "epic", "kl", "saliency", "returns")


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    episodes: int = 50
    """Episodes rolled out when a data source is a policy artifact."""
    split: str = "test"
    """Preference split for accuracy: train, val, test or all."""
    gamma: float = 0.99
    """EPIC discount."""
    epic_samples: int = 1024
    """Coverage transitions canonicalised by EPIC."""
    epic_mean_samples: int = 256
    """Samples of (A, S') and S for EPIC's expectations."""
    episode: int = 0
    """Which episode of the data saliency plots."""
    kl_hidden: tuple[int, ...] = (128, 128, 128)
    """KL discriminator hidden widths (thesis: 128x128x128)."""
    kl_lr: float = 1e-3
    """KL discriminator Adam learning rate."""
    kl_weight_decay: float = 1e-4
    """KL discriminator Adam weight decay."""
    kl_max_epochs: int = 50
    """KL discriminator epochs at most (early stopping on held-out loss)."""
    kl_trajectories: int = 50
    """KL: use at most this many random trajectories of each set (thesis: 50 vs 50)."""
    seed: int = 0
    """Seed of rollouts, EPIC samples and the discriminator."""

    @property
    def kl(self) -> ev.KLConfig:
        return ev.KLConfig(hidden=self.kl_hidden, lr=self.kl_lr, weight_decay=self.kl_weight_decay,
                           max_epochs=self.kl_max_epochs, seed=self.seed)

    def __post_init__(self):
        if self.episodes < 1:
            raise UsageError(f"--episodes {self.episodes} must be at least 1")
        if self.split not in ("train", "val", "test", "all"):
            raise UsageError(f"--split {self.split!r} is not one of train, val, test, all")


def load_data(path: str | os.PathLike, episodes: int, rng: np.random.Generator,
              what: str = "--trajectories") -> Trajectories:
    """Trajectories from a trajectories, preferences (train split) or policy artifact."""
    art = load_artifact(path, ("trajectories", "preferences", "policy"), what=what)
    if art.kind == "trajectories":
        from hrirobust.core.trajectories import load_trajectories

        return load_trajectories(path, what)
    if art.kind == "preferences":
        from hrirobust.prefs.dataset import load_dataset

        ds = load_dataset(path, what)
        return ds.trajectories.subset(ds.splits["train"].index)
    from hrirobust.rl.policies import load_policy
    from hrirobust.rl.rollout import rollout

    pol = load_policy(path, what=what)
    return rollout(pol, pol.env_id, episodes, rng)


def _name(path: str | os.PathLike) -> str:
    return Path(path).name or str(path)


def accuracy(reward: str, prefs: str, cfg: EvalConfig) -> dict:
    """Loss and accuracy of a learned reward on a preference set (all of its splits or one)."""
    import torch

    from hrirobust.prefs.dataset import load_dataset

    rew = LoadedReward(reward)
    ds = load_dataset(prefs, env_id=rew.env_id)
    rew.check_features(ds.trajectories.feature_names, "--prefs")
    x = torch.as_tensor(ds.trajectories.features[..., rew.columns], dtype=torch.float32)
    mask = torch.as_tensor(ds.trajectories.mask, dtype=torch.float32)
    names = ("train", "val", "test") if cfg.split == "all" else (cfg.split,)
    out: dict = {}
    for n in names:
        for k, v in evaluate_pairs(rew.net, x, mask, ds.splits[n]).items():
            out[f"{n}/{k}"] = v
    return out


def _feature_fn(spec: str, env_id: str, names: Sequence[str]):
    if spec == "true":
        return ev.true_reward_on_features(env_id, names), "true"
    rew = LoadedReward(spec)
    rew.check_env(env_id, "--reward")
    rew.check_features(names)
    return rew.per_step, _name(spec)


def epic(rewards: Sequence[str], coverage: Sequence[str], cfg: EvalConfig, rng: np.random.Generator) -> dict:
    """EPIC distance between two rewards (a reward artifact or "true") on each coverage set."""
    if len(rewards) != 2:
        raise UsageError(f"reward-eval epic compares two rewards; got {len(rewards)} --reward (give two; "
                         "'true' is the env's true reward)")
    if not coverage:
        raise UsageError("reward-eval epic needs --coverage data (prefs, trajectories or policy artifacts)")
    first = next(r for r in rewards if r != "true") if any(r != "true" for r in rewards) else None
    env_id = LoadedReward(first).env_id if first else None
    out: dict = {}
    for c in coverage:
        trajs = load_data(c, cfg.episodes, rng, "--coverage")
        if env_id is not None and trajs.env_id != env_id:
            raise UsageError(f"--coverage {c} holds {trajs.env_id!r} episodes, but --reward {first} "
                             f"was learned on {env_id!r}")
        ft = ev.feature_transitions(trajs)
        (fa, na), (fb, nb) = (_feature_fn(r, trajs.env_id, trajs.feature_names) for r in rewards)
        d = ev.epic_distance(ft.reward(fa), ft.reward(fb), ft.s, ft.a, ft.s2, rng, gamma=cfg.gamma,
                             n_samples=cfg.epic_samples, n_mean=cfg.epic_mean_samples)
        out[f"epic/{na}~{nb}@{_name(c)}"] = d
    return out


def kl(data: Sequence[str], cfg: EvalConfig, rng: np.random.Generator) -> dict:
    """Symmetric KL between the state-action distributions of two data sources (p, q)."""
    if len(data) != 2:
        raise UsageError(f"reward-eval kl compares two data sets; got {len(data)} --trajectories")
    p, q = (load_data(d, cfg.episodes, rng) for d in data)
    p, q = (t if len(t) <= cfg.kl_trajectories else t.subset(np.sort(rng.choice(len(t), cfg.kl_trajectories, replace=False)))
            for t in (p, q))
    if p.obs.shape[2] != q.obs.shape[2] or p.actions.shape[2] != q.actions.shape[2]:
        raise UsageError(f"--trajectories {data[0]} and {data[1]} have different observation/action sizes")
    xp, gp = ev.state_action_samples(p)
    xq, gq = ev.state_action_samples(q)
    res = ev.discriminator_kl(xp, xq, cfg.kl, gp, gq)
    return {f"kl/{k}": v for k, v in res.items()} | {"kl/p": _name(data[0]), "kl/q": _name(data[1]),
                                                      "kl/trajectories_p": len(p), "kl/trajectories_q": len(q)}


def saliency(reward: str, data: str, cfg: EvalConfig, rng: np.random.Generator, out_dir: Path) -> dict:
    """Saliency and spread heatmaps of one episode; returns the arrays' summary."""
    rew = LoadedReward(reward)
    trajs = load_data(data, cfg.episodes, rng)
    rew.check_env(trajs.env_id, "--reward")
    rew.check_features(trajs.feature_names)
    if not 0 <= cfg.episode < len(trajs):
        raise UsageError(f"--episode {cfg.episode}: the data has {len(trajs)} episodes")
    t = trajs.subset([cfg.episode])
    x = t.features[0, : t.lengths[0]][:, rew.columns]  # (T, F_view)
    grad = ev.saliency(rew.net, x)  # (T, F_view)
    sp = ev.spread(x)
    names = rew.view_names
    ev.plot_heatmap(out_dir / "saliency.png", grad.T, names, "timestep",
                    f"d reward / d feature along episode {cfg.episode} of {_name(data)}")
    stats = np.stack([sp["std"], sp["variance"], sp["range"]], axis=1)  # (F, 3)
    ev.plot_heatmap(out_dir / "spread.png", stats, names, "statistic over the episode",
                    f"feature spread, episode {cfg.episode} of {_name(data)}",
                    col_names=["std", "variance", "range"], diverging=False)
    np.savez_compressed(out_dir / "saliency.npz", saliency=grad, std=sp["std"], variance=sp["variance"],
                        range=sp["range"], features=x)
    mean_grad = grad.mean(axis=0)
    return {f"saliency/mean/{n}": float(g) for n, g in zip(names, mean_grad)} | {
        f"spread/range/{n}": float(r) for n, r in zip(names, sp["range"])}


def returns(reward: str, data: Sequence[str], cfg: EvalConfig, rng: np.random.Generator) -> dict:
    """Learned and true return (and success) of each data source: does the reward prefer PREF?"""
    rew = LoadedReward(reward)
    out: dict = {}
    for d in data:
        trajs = load_data(d, cfg.episodes, rng)
        rew.check_env(trajs.env_id, "--reward")
        n = _name(d)
        out[f"{n}/learned_return"] = float(rew.returns(trajs).mean())
        out[f"{n}/true_return"] = float(trajs.returns.mean())
        if trajs.success is not None:
            out[f"{n}/success"] = float(trajs.success.mean())
        out[f"{n}/episodes"] = len(trajs)
    if len(data) >= 2:
        a, b = _name(data[0]), _name(data[1])
        out[f"prefers {a} over {b}"] = bool(out[f"{a}/learned_return"] > out[f"{b}/learned_return"])
    return out
