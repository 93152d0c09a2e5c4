"""Diagnostics of learned rewards: EPIC distance, discriminator KL, gradient saliency, plots.

* `epic_distance` (Gleave et al. 2021): canonicalise each reward on a coverage distribution,
  C(R)(s,a,s') = R(s,a,s') + gamma E[R(s',A,S')] - E[R(s,A,S')] - gamma E[R(S,A,S')],
  then D = sqrt((1 - rho) / 2), rho the Pearson correlation of the canonical rewards.
  The same (A, S') and S samples serve both rewards, so potential shaping cancels exactly.
* `discriminator_kl`: a 128x128x128 MLP separates samples of p (label 0) from q (label 1) with
  class-balanced BCE; at the optimum its logit is log q/p, so D_KL(p||q) = -mean(logit on p)
  and D_KL(q||p) = mean(logit on q), evaluated on held-out samples; the sum is reported.
* `saliency`: d r_t / d x_t for each feature at each step of a rollout, and the spread of each
  feature over it (std, variance, range).

Rewards over feature rows (what reward-fit learns, and the true reward where the env gives it in
closed form) enter EPIC through `FeatureTransitions`: a row's action columns are the action
and its other columns the state after the step, so R(s, a, s') = f(row(a, s')).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hrirobust.core.errors import UsageError
from hrirobust.core.rng import torch_seed
from hrirobust.core.trajectories import Trajectories

RewardFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""R(s, a, s') on (n, ...) arrays -> (n,)."""


# ----------------------------------------------------------------------------- EPIC

def canonicalise(reward: RewardFn, s: np.ndarray, a: np.ndarray, s2: np.ndarray,
                 mean_a: np.ndarray, mean_s2: np.ndarray, mean_s: np.ndarray, gamma: float) -> np.ndarray:
    """(n,) canonically shaped rewards of n transitions.

    Args:
        s, a, s2: (n, ...) the transitions to canonicalise.
        mean_a, mean_s2: (m, ...) samples of A and S' for the expectations.
        mean_s: (m, ...) samples of S (with mean_a, mean_s2) for the constant term.
    """
    n, m = len(s), len(mean_a)

    def expect(states: np.ndarray) -> np.ndarray:  # (k,) E_{A,S'}[R(state, A, S')]
        k = len(states)
        big_s = np.repeat(states, m, axis=0)
        big_a = np.tile(mean_a, (k,) + (1,) * (mean_a.ndim - 1))
        big_s2 = np.tile(mean_s2, (k,) + (1,) * (mean_s2.ndim - 1))
        return np.asarray(reward(big_s, big_a, big_s2), dtype=np.float64).reshape(k, m).mean(axis=1)

    r = np.asarray(reward(s, a, s2), dtype=np.float64)
    const = float(np.asarray(reward(mean_s, mean_a, mean_s2), dtype=np.float64).mean())
    chunk = max(1, 200_000 // max(m, 1))
    e_next = np.concatenate([expect(s2[i:i + chunk]) for i in range(0, n, chunk)])
    e_here = np.concatenate([expect(s[i:i + chunk]) for i in range(0, n, chunk)])
    return r + gamma * e_next - e_here - gamma * const


def pearson_distance(x: np.ndarray, y: np.ndarray) -> float:
    """sqrt((1 - rho) / 2); a constant reward has no direction, so its distance is 0.5 by convention."""
    sx, sy = x.std(), y.std()
    if sx < 1e-12 or sy < 1e-12:
        return 0.5
    rho = float(np.mean((x - x.mean()) * (y - y.mean())) / (sx * sy))
    return float(np.sqrt(max(0.0, 1.0 - min(rho, 1.0)) / 2.0))


def epic_distance(reward_a: RewardFn, reward_b: RewardFn, s: np.ndarray, a: np.ndarray,
                  s2: np.ndarray, rng: np.random.Generator, gamma: float = 0.99,
                  n_samples: int = 512, n_mean: int = 256) -> float:
    """EPIC distance of two rewards on the coverage transitions (s, a, s').

    `n_samples` transitions are canonicalised, with `n_mean` samples of A, S' and S (drawn
    independently from the coverage marginals) for the expectations.
    """
    n = len(s)
    if n < 2:
        raise UsageError("EPIC needs at least 2 coverage transitions; give more --coverage data")
    pick = rng.choice(n, size=min(n_samples, n), replace=False)
    states = np.concatenate([s, s2])  # the state marginal: both ends of every transition
    ia = rng.choice(n, size=n_mean)
    js2, js = rng.choice(len(states), size=n_mean), rng.choice(len(states), size=n_mean)
    args = (a[ia], states[js2], states[js], gamma)
    ca = canonicalise(reward_a, s[pick], a[pick], s2[pick], *args)
    cb = canonicalise(reward_b, s[pick], a[pick], s2[pick], *args)
    return pearson_distance(ca, cb)


@dataclasses.dataclass(frozen=True)
class FeatureTransitions:
    """Coverage transitions in feature space: R(s, a, s') = f(row(a, s'))."""

    s: np.ndarray
    """(n, n_state) state columns of the previous step's row."""
    a: np.ndarray
    """(n, n_action) action columns of this step's row."""
    s2: np.ndarray
    """(n, n_state) state columns of this step's row."""
    action_cols: np.ndarray
    state_cols: np.ndarray
    n_features: int

    def row(self, a: np.ndarray, s2: np.ndarray) -> np.ndarray:
        x = np.empty((len(a), self.n_features), dtype=np.float32)
        x[:, self.action_cols] = a
        x[:, self.state_cols] = s2
        return x

    def reward(self, f: Callable[[np.ndarray], np.ndarray]) -> RewardFn:
        """An EPIC reward from f: (n, n_features) rows -> (n,)."""
        return lambda s, a, s2: f(self.row(a, s2))


def action_columns(trajs: Trajectories) -> np.ndarray:
    """Feature columns that equal one of the action components on every real step."""
    m = trajs.mask
    f = trajs.features[m]  # (steps, F)
    act = trajs.actions[m].astype(np.float32)  # (steps, A)
    cols = [c for c in range(f.shape[1]) if any(np.allclose(f[:, c], act[:, k], atol=1e-6)
                                              for k in range(act.shape[1]))]
    return np.asarray(cols, dtype=np.int64)


def feature_transitions(trajs: Trajectories) -> FeatureTransitions:
    """Steps t >= 1 of every episode as (state of row t-1, action of row t, state of row t)."""
    acols = action_columns(trajs)
    scols = np.setdiff1d(np.arange(trajs.features.shape[2]), acols)
    f = trajs.features
    valid = trajs.mask.copy()
    valid[:, 0] = False  # no previous row
    prev = np.roll(f, 1, axis=1)
    return FeatureTransitions(s=prev[valid][:, scols], a=f[valid][:, acols], s2=f[valid][:, scols],
                              action_cols=acols, state_cols=scols, n_features=f.shape[2])


def true_reward_on_features(env_id: str, feature_names: Sequence[str]) -> Callable[[np.ndarray], np.ndarray]:
    """The env's true per-step reward as a function of feature rows, where it has a closed form."""
    names = list(feature_names)
    if env_id == "hrirobust/Reacher-v0":
        from hrirobust.envs.reacher import reacher_reward_terms

        di = [names.index(n) for n in ("diff_x", "diff_y", "diff_z")]
        ai = [names.index(n) for n in ("torque_1", "torque_2")]

        def reacher(x: np.ndarray) -> np.ndarray:
            terms = reacher_reward_terms(x[:, di].astype(np.float64), x[:, ai].astype(np.float64))
            return sum(terms.values())

        return reacher
    if env_id == "hrirobust/FeedingStaticHuman-v0":
        return _feeding_true_reward(names)
    raise UsageError(
        f"--reward true: {env_id} has no closed-form true reward on its features (its reward "
        "depends on the previous state); compare two learned rewards instead"
    )


def _feeding_true_reward(names: list[str]) -> Callable[[np.ndarray], np.ndarray]:
    """Feeding's reward terms (`hrirobust.envs.assistive.feeding`) recomputed from one feature
    row: every term is a function of that row (the row carries the previous spoon position). The
    human's action term is zero for the static person of FeedingStaticHuman-v0."""
    from hrirobust.envs.assistive.core import CONTROL_DT
    from hrirobust.envs.assistive.feeding import FORCE_LIMIT

    col = {n: i for i, n in enumerate(names)}
    diff = [col[f"spoon_minus_target_{c}"] for c in "xyz"]
    act = [col[f"action_{i}"] for i in range(7)]
    spoon, prev = [col[f"spoon_pos_{c}"] for c in "xyz"], [col[f"prev_spoon_pos_{c}"] for c in "xyz"]

    def feeding(x: np.ndarray) -> np.ndarray:
        x = x.astype(np.float64)
        f_s, f_rh = x[:, col["spoon_force_on_human"]], x[:, col["robot_force_on_human"]]
        return (-np.linalg.norm(x[:, diff], axis=1) - 0.01 * np.linalg.norm(x[:, act], axis=1)
                + 20.0 * x[:, col["foods_in_mouth"]] - 5.0 * x[:, col["foods_on_floor"]]
                - 0.25 * np.linalg.norm(x[:, spoon] - x[:, prev], axis=1) / CONTROL_DT
                - 0.01 * np.maximum(f_rh - f_s, 0.0) - 0.05 * f_s * (f_s >= FORCE_LIMIT)
                - x[:, col["foods_hit_human"]] - x[:, col["sum_food_mouth_vel"]])

    return feeding


# ----------------------------------------------------------------------------- KL

@dataclasses.dataclass(frozen=True)
class KLConfig:
    hidden: tuple[int, ...] = (128, 128, 128)
    """Discriminator hidden widths (thesis: 128x128x128)."""
    lr: float = 1e-3
    """Adam learning rate."""
    weight_decay: float = 1e-4
    """Adam weight decay."""
    batch: int = 512
    """Samples per step."""
    max_epochs: int = 50
    """Upper bound on epochs; early stopping on the held-out loss with `patience`."""
    patience: int = 5
    """Epochs without a lower held-out loss before stopping."""
    val_fraction: float = 0.3
    """Fraction of each sample set held out (early stopping and the KL estimate)."""
    seed: int = 0
    threads: int = 1
    """Torch CPU threads (0: torch's default); one is fastest on a loaded 2-core machine."""


def _mlp(n_in: int, hidden: Sequence[int]) -> nn.Module:
    layers: list[nn.Module] = []
    d = n_in
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ReLU()]
        d = h
    layers.append(nn.Linear(d, 1))
    return nn.Sequential(*layers)


def discriminator_kl(p: np.ndarray, q: np.ndarray, cfg: KLConfig = KLConfig(),
                     groups_p: np.ndarray | None = None, groups_q: np.ndarray | None = None) -> dict:
    """Symmetric KL between the distributions of samples p (n_p, d) and q (n_q, d).

    Args:
        groups_p, groups_q: optional (n,) group ids (e.g. the trajectory of each step); the
            held-out split then keeps whole groups together, as the thesis splits trajectories.

    Returns kl_pq, kl_qp, kl (their sum) and the held-out accuracy of the discriminator.
    """
    from hrirobust.reward.model import torch_threads

    with torch_threads(cfg.threads):
        return _discriminator_kl(p, q, cfg, groups_p, groups_q)


def _discriminator_kl(p, q, cfg: KLConfig, groups_p, groups_q) -> dict:
    rng = np.random.default_rng(cfg.seed)

    def split(x: np.ndarray, groups: np.ndarray | None):
        g = np.arange(len(x)) if groups is None else np.asarray(groups)
        ug = np.unique(g)
        n_val = max(1, int(round(cfg.val_fraction * len(ug))))
        held = np.isin(g, rng.choice(ug, size=n_val, replace=False))
        if held.all() or not held.any():
            raise UsageError("KL: too few samples (or trajectories) to hold some out; give more data")
        return x[~held], x[held]

    ptr, pva = split(np.asarray(p, np.float32), groups_p)
    qtr, qva = split(np.asarray(q, np.float32), groups_q)
    both = np.concatenate([ptr, qtr])
    mean, std = both.mean(0), both.std(0)
    std = np.where(std > 1e-8, std, 1.0)

    def t(x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor((x - mean) / std, dtype=torch.float32)

    xtr = torch.cat([t(ptr), t(qtr)])
    ytr = torch.cat([torch.zeros(len(ptr)), torch.ones(len(qtr))])
    wtr = torch.cat([torch.full((len(ptr),), 0.5 / len(ptr)), torch.full((len(qtr),), 0.5 / len(qtr))])
    xva = torch.cat([t(pva), t(qva)])
    yva = torch.cat([torch.zeros(len(pva)), torch.ones(len(qva))])
    wva = torch.cat([torch.full((len(pva),), 0.5 / len(pva)), torch.full((len(qva),), 0.5 / len(qva))])
    with torch_seed(cfg.seed):
        net = _mlp(xtr.shape[1], cfg.hidden)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(cfg.seed)
    best, best_state, bad = float("inf"), None, 0
    for _ in range(cfg.max_epochs):
        net.train()
        order = torch.randperm(len(xtr), generator=gen)
        for start in range(0, len(order), cfg.batch):
            idx = order[start:start + cfg.batch]
            logit = net(xtr[idx]).squeeze(-1)
            # class-balanced BCE: each class weighs half, so the optimal logit is log q/p
            loss = (F.binary_cross_entropy_with_logits(logit, ytr[idx], reduction="none") * wtr[idx]).sum() \
                * (len(xtr) / len(idx))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        net.eval()
        with torch.no_grad():
            v = float((F.binary_cross_entropy_with_logits(net(xva).squeeze(-1), yva, reduction="none") * wva).sum())
        if v < best - 1e-5:
            best, best_state, bad = v, {k: x.clone() for k, x in net.state_dict().items()}, 0
        else:
            bad += 1
            if bad >= cfg.patience:
                break
    net.load_state_dict(best_state)
    with torch.no_grad():
        lp = net(t(pva)).squeeze(-1).numpy()
        lq = net(t(qva)).squeeze(-1).numpy()
    kl_pq, kl_qp = float(-lp.mean()), float(lq.mean())
    acc = 0.5 * float((lp < 0).mean()) + 0.5 * float((lq > 0).mean())
    return {"kl_pq": kl_pq, "kl_qp": kl_qp, "kl": kl_pq + kl_qp, "discriminator_accuracy": acc,
            "heldout_loss": best}


def state_action_samples(trajs: Trajectories) -> tuple[np.ndarray, np.ndarray]:
    """(steps, obs_dim + act_dim) observation-action rows of real steps, and their episode ids."""
    m = trajs.mask
    x = np.concatenate([trajs.obs, trajs.actions.astype(trajs.obs.dtype)], axis=2)[m]
    ep = np.broadcast_to(np.arange(len(trajs))[:, None], m.shape)[m]
    return x.astype(np.float32), ep


# ----------------------------------------------------------------------------- saliency

def saliency(net: nn.Module, x: np.ndarray) -> np.ndarray:
    """(T, F) gradient of the per-step reward r_t with respect to the features x_t of step t."""
    xt = torch.as_tensor(np.asarray(x, np.float32)).requires_grad_(True)
    r = net(xt)  # (T,) steps are independent, so d sum / d x_t = d r_t / d x_t
    (grad,) = torch.autograd.grad(r.sum(), xt)
    return grad.numpy()


def spread(x: np.ndarray) -> dict[str, np.ndarray]:
    """(F,) each: std, variance and range of each feature over one trajectory's (T, F) rows."""
    return {"std": x.std(0), "variance": x.var(0), "range": x.max(0) - x.min(0)}


def plot_heatmap(path, values: np.ndarray, row_names: Sequence[str], col_label: str, title: str,
                 col_names: Sequence[str] | None = None, diverging: bool = True) -> None:
    """A (rows, cols) heatmap with the row (feature) names on the y axis, written to `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hrirobust.core.artifacts import atomic_path

    rows, cols = values.shape
    fig, ax = plt.subplots(figsize=(min(12, 2 + 0.18 * cols + (1.5 if col_names else 0)), 1 + 0.32 * rows))
    if diverging:
        lim = float(np.abs(values).max()) or 1.0
        im = ax.imshow(values, aspect="auto", cmap="RdBu_r", vmin=-lim, vmax=lim, interpolation="nearest")
    else:
        im = ax.imshow(values, aspect="auto", cmap="viridis", interpolation="nearest")
    ax.set_yticks(range(rows))
    ax.set_yticklabels(list(row_names), fontsize=8)
    if col_names is not None:
        ax.set_xticks(range(cols))
        ax.set_xticklabels(list(col_names), fontsize=8)
    ax.set_xlabel(col_label)
    ax.set_title(title, fontsize=10)
    fig.colorbar(im, ax=ax)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
