"""Naturalness measures: how far an adversary's states are from a canonical human's (thesis §6.2-6.4).

One interface, `Measure`, over per-state key-feature vectors ((N, F) float32), three methods:

* "lsgan": least-squares GAN discriminator (Mao et al. 2017; thesis eqs. 6.2, 6.5-6.6) trained to
  min w_o E_other[(D - 1)^2] + w_c E_canon[(D + 1)^2]. Its optimum is
  D* = (w_o a p + w_c b p_H) / (w_o p + w_c p_H) (targets a = +1 other, b = -1 canonical;
  eq. 6.3's closed form). The adversary's cost is eq. 6.6's D^2 / 2 where D >= 0 and 0 where the
  state is classed canonical (`cost_form="hinge"`, in [0, 0.5]); `cost_form="eq6.6"` is D^2 / 2
  everywhere (on D clipped to [b, a]).
* "kl": logistic discriminator (eq. 6.7), min w_o E_other[log(1 + e^-D)] + w_c E_canon[log(1 + e^D)],
  optimum D* = log(w_o p / (w_c p_H)); cost D (eq. 6.8), clipped to [-10, 10].
* "mmd": maximum mean discrepancy with an RBF kernel (Gretton et al. 2012), no discriminator.
  Bandwidth by the median heuristic on the canonical states (so it is the same whichever
  adversary the measure meets first, and naturalness is comparable across adversaries; a pooled
  median grows with a far-off adversary until everything looks typical). The per-state cost is the
  witness function f(x) = mean_j k(x, o_j) - mean_i k(x, c_i) (in [-1, 1]) over a reference
  sample of canonical states and of the latest `other` states: f is the functional derivative of
  MMD^2 with respect to the adversary's state distribution, so it is what an adversary minimising
  MMD^2 should pay per state.

Every method turns its output into p_canonical(x), the probability that x is canonical under
class weights w_c, w_o: (a - D) / (a - b) for LS-GAN (exact at the optimum), sigmoid(-D) for the
logistic discriminator, and for MMD min(1, k_c / (2 q)), with k_c the mean kernel value against
the canonical reference set and q the 1% quantile of k_c over that set (leave-one-out): for MMD a
state is canonical when it is typical of the canonical data, a one-class rule, as MMD has no
discriminator. (The witness sign, k_o > k_c, is no classifier of naturalness: it classes about
half of a set drawn from the canonical distribution itself unnatural, and a kernel-smoothed
density ratio classes a spread-out set around the canonical one canonical.) MMD ignores the class
weights. A state is classed canonical when p_canonical > 1/2 (D < 0 for the discriminators,
thesis §6.4), and the naturalness of a set of states is the fraction classed canonical.

Training tricks (thesis §6.4, "Improving GAN training"), defaults of `MeasureConfig`: inputs
standardised by the canonical set's per-feature mean and std (fixed on the first update);
Gaussian instance noise on both classes' inputs with per-feature std = 10 x that feature's
canonical std, annealed by x0.98 per update; a gradient penalty 0.3 E_canon[|grad_x D|^2] on the
(noisy) canonical inputs, the zero-centred penalty of AMP (Peng et al. 2021), an LS-GAN motion
prior; canonical-data loss weight 4 against 1 for the other data. The weights also set the
classification threshold (a state is canonical when 4 p_H > p at the optimum).

Key features (thesis §6.4, "How to compute the natural-adversarial curve on a new domain": robot
pose, velocities and contact forces; observation-only, memory-less discriminator) are read from
the human's observation before and after each step, so the adversary's PPO can compute them from
its own transitions. Per env (`KEY_FEATURES`):

* ItchScratching-v0 (human obs 34): robot pose = tool position and orientation (7); human pose =
  10 arm joint angles and the shoulder, elbow and wrist positions (19); velocities (per step) of
  the tool position and of the joint angles (13); contact forces = robot force on the human and
  tool force at the itch (2). 41 features. Left out: the itch target and tool - target, which
  carry the hidden itch point rather than how the person moves.
* AssistiveReacher-v0 (human obs 7): fingertip (the robot's pose, from fingertip - human + human)
  and human position (4), their per-step velocities (4), contact flag (1). 9 features. Left out:
  target - human (the hidden target).
* Feeding-v0 (human obs 10): spoon position (3), head joint angles (3), their per-step velocities
  (6), robot force on the person (1). 13 features. Left out: spoon - mouth.

Velocities need the observation after the step; with autoreset envs, pass the final observation
of an episode's last step, not the next episode's first.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from hrirobust.core.artifacts import (
    ArtifactWriter,
    check_arrays,
    load_artifact,
    load_state,
    write_artifact,
)
from hrirobust.core.config import check_positive, check_seed
from hrirobust.core.errors import UsageError
from hrirobust.core.trajectories import PairTrajectories

__all__ = [
    "METHODS", "KIND", "SCHEMA", "MeasureConfig", "Measure", "LSGANMeasure", "KLMeasure", "MMDMeasure",
    "make_measure", "measure_from_state", "save_measure", "load_measure", "mmd2", "median_bandwidth",
    "KEY_FEATURES", "key_feature_names", "key_features_from_obs", "key_features", "state_cost_fn",
    "check_compatible", "NaturalnessConfig", "score_naturalness",
]

METHODS = ("lsgan", "kl", "mmd")
KIND = "rigid-naturalness"
SCHEMA = 1
_STD_FLOOR = 1e-3
_CLIP_Z = 20.0
"""Standardised inputs are clipped to +-20: a feature constant in the canonical data (a contact
that never happens there) would otherwise blow up when the adversary makes it happen."""
_KL_CLIP = 10.0


@dataclasses.dataclass
class MeasureConfig:
    """Settings of a measure (the thesis' tricks are the defaults; see the module docstring)."""

    hidden: tuple[int, ...] = (64, 64)
    """Discriminator hidden layer sizes (LeakyReLU MLP)."""
    lr: float = 1e-3
    batch_size: int = 256
    """States per class per discriminator step (sampled with replacement)."""
    noise_scale: float = 10.0
    """Instance noise std as a multiple of each feature's canonical std, at the first update."""
    noise_decay: float = 0.98
    """Noise multiplier per update."""
    grad_penalty: float = 0.3
    canonical_weight: float = 4.0
    other_weight: float = 1.0
    target_other: float = 1.0
    """LS-GAN target a of the other (adversary) data."""
    target_canonical: float = -1.0
    """LS-GAN target b of the canonical data."""
    cost_form: str = "hinge"
    """LS-GAN cost: "hinge" (D^2/2 where D >= midpoint, else 0) or "eq6.6" (D^2/2)."""
    max_reference: int = 2000
    """MMD: states kept per reference set (a random subsample)."""
    bandwidth: float | None = None
    """MMD: RBF bandwidth in standardised units; None = median heuristic."""
    typical_quantile: float = 0.01
    """MMD: a state with a canonical kernel density below this quantile of the canonical states'
    own is not canonical."""
    seed: int = 0

    def __post_init__(self):
        self.hidden = tuple(int(h) for h in self.hidden)
        if self.cost_form not in ("hinge", "eq6.6"):
            raise UsageError(f"config key 'cost_form' = {self.cost_form!r} must be 'hinge' or 'eq6.6'")
        if not self.target_other > self.target_canonical:
            raise UsageError("config key 'target_other' must exceed 'target_canonical'")
        check_positive(self, "hidden", "lr", "batch_size", "noise_decay", "canonical_weight", "other_weight",
                       "max_reference", "bandwidth")
        if not 0.0 <= self.typical_quantile < 1.0:
            raise UsageError(f"config key 'typical_quantile' = {self.typical_quantile} must be in [0, 1)")
        check_positive(self, "noise_scale", "grad_penalty", allow_zero=True)
        check_seed(self.seed)


def _as_x(x: np.ndarray, n_features: int, what: str = "x") -> np.ndarray:
    x = np.asarray(x, dtype=np.float32)
    if x.ndim != 2 or x.shape[1] != n_features:
        raise ValueError(f"{what} has shape {x.shape}, expected (N, {n_features})")
    return x


class Measure:
    """A naturalness measure over (N, F) feature vectors; see the module docstring.

    Subclasses implement `update`, `score`, `cost`, `p_canonical`, `divergence` and the array state.
    """

    method: str = ""

    def __init__(self, n_features: int, config: MeasureConfig | None = None, **cfg: Any):
        if n_features < 1:
            raise ValueError(f"n_features must be >= 1, got {n_features}")
        self.n_features = int(n_features)
        self.config = config if config is not None else MeasureConfig(**cfg)
        self.updates = 0
        self.mean: np.ndarray | None = None
        self.std: np.ndarray | None = None
        self._rng = np.random.default_rng(self.config.seed)

    # -- standardisation ---------------------------------------------------------------------
    def _fix_scale(self, canonical: np.ndarray) -> None:
        if self.mean is None:
            self.mean = canonical.mean(0).astype(np.float32)
            self.std = np.maximum(canonical.std(0), _STD_FLOOR).astype(np.float32)
            self._raw_std = canonical.std(0).astype(np.float32)

    def _z(self, x: np.ndarray) -> np.ndarray:
        if self.mean is None:
            raise RuntimeError("the measure has not seen canonical data yet: call update or fit first")
        return np.clip((x - self.mean) / self.std, -_CLIP_Z, _CLIP_Z).astype(np.float32)

    @property
    def noise_std(self) -> np.ndarray:
        """(F,) the instance-noise std (standardised units) of the next update."""
        rel = getattr(self, "_raw_std", self.std) / self.std
        return (self.config.noise_scale * self.config.noise_decay ** self.updates * rel).astype(np.float32)

    # -- the interface -----------------------------------------------------------------------
    def update(self, canonical: np.ndarray, other: np.ndarray) -> dict[str, float]:
        """One training step on canonical vs other states (GAIL-style, once per policy step)."""
        raise NotImplementedError

    def fit(self, canonical: np.ndarray, other: np.ndarray, steps: int = 500) -> dict[str, float]:
        """`steps` updates; returns the last one's statistics."""
        stats: dict[str, float] = {}
        for _ in range(max(1, int(steps))):
            stats = self.update(canonical, other)
        return stats

    def score(self, x: np.ndarray) -> np.ndarray:
        """(N,) the raw output (LS-GAN D, logistic logit, MMD witness); larger = less canonical."""
        raise NotImplementedError

    def cost(self, x: np.ndarray) -> np.ndarray:
        """(N,) per-state unnaturalness for the adversary's reward -R - lambda * cost."""
        raise NotImplementedError

    def p_canonical(self, x: np.ndarray) -> np.ndarray:
        """(N,) probability in [0, 1] that each state is canonical."""
        raise NotImplementedError

    def is_canonical(self, x: np.ndarray) -> np.ndarray:
        """(N,) bool: the state is classed canonical (p_canonical > 1/2)."""
        return self.p_canonical(x) > 0.5

    def naturalness(self, x: np.ndarray) -> float:
        """Fraction of the states classed canonical (the frontier's x coordinate)."""
        c = self.is_canonical(x)
        return float(c.mean()) if c.size else float("nan")

    def divergence(self, canonical: np.ndarray, other: np.ndarray) -> float:
        """An estimate of the divergence the measure stands for (chi^2, KL or MMD^2)."""
        raise NotImplementedError

    # -- state -------------------------------------------------------------------------------
    def _arrays(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def _load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        raise NotImplementedError

    def state_dict(self) -> dict[str, Any]:
        """{"method", "n_features", "config", "updates", "arrays": {name: ndarray}}."""
        arrays = {} if self.mean is None else {"mean": self.mean, "std": self.std, "raw_std": self._raw_std}
        arrays.update(self._arrays())
        return {"method": self.method, "n_features": self.n_features,
                "config": dataclasses.asdict(self.config), "updates": self.updates,
                "arrays": {k: np.asarray(v) for k, v in arrays.items()}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("method") != self.method or int(state.get("n_features", -1)) != self.n_features:
            raise ValueError(f"state of a {state.get('method')} measure on {state.get('n_features')} features "
                             f"does not fit a {self.method} measure on {self.n_features}")
        arrays = dict(state["arrays"])
        self.updates = int(state.get("updates", 0))
        if "mean" in arrays:
            self.mean = np.asarray(arrays.pop("mean"), np.float32)
            self.std = np.asarray(arrays.pop("std"), np.float32)
            self._raw_std = np.asarray(arrays.pop("raw_std"), np.float32)
        self._load_arrays(arrays)


# --- discriminators ---------------------------------------------------------------------------

def _mlp(n_in: int, hidden: Sequence[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(n_in, h), nn.LeakyReLU(0.2)]
        n_in = h
    layers.append(nn.Linear(n_in, 1))
    return nn.Sequential(*layers)


class _Discriminator(Measure):
    """Shared machinery of the two discriminator measures: net, noise, penalty, weights."""

    def __init__(self, n_features: int, config: MeasureConfig | None = None, **cfg: Any):
        super().__init__(n_features, config, **cfg)
        gen = torch.Generator().manual_seed(int(self.config.seed))
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(self.config.seed))
            self.net = _mlp(self.n_features, self.config.hidden)
        self._gen = gen
        self.opt = torch.optim.Adam(self.net.parameters(), lr=self.config.lr)

    def _loss_terms(self, d_other: torch.Tensor, d_canon: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def update(self, canonical: np.ndarray, other: np.ndarray) -> dict[str, float]:
        canonical = _as_x(canonical, self.n_features, "canonical")
        other = _as_x(other, self.n_features, "other")
        if len(canonical) == 0 or len(other) == 0:
            raise ValueError("update needs at least one canonical and one other state")
        self._fix_scale(canonical)
        cfg, b = self.config, self.config.batch_size
        xc = torch.from_numpy(self._z(canonical[self._rng.integers(0, len(canonical), b)]))
        xo = torch.from_numpy(self._z(other[self._rng.integers(0, len(other), b)]))
        sd = torch.from_numpy(self.noise_std)
        if float(sd.max()) > 0:
            xc = xc + sd * torch.randn(xc.shape, generator=self._gen)
            xo = xo + sd * torch.randn(xo.shape, generator=self._gen)
        xc.requires_grad_(cfg.grad_penalty > 0)
        d_c, d_o = self.net(xc).squeeze(-1), self.net(xo).squeeze(-1)
        l_o, l_c = self._loss_terms(d_o, d_c)
        loss = cfg.other_weight * l_o + cfg.canonical_weight * l_c
        gp = torch.zeros(())
        if cfg.grad_penalty > 0:
            (g,) = torch.autograd.grad(d_c.sum(), xc, create_graph=True)
            gp = g.square().sum(1).mean()
            loss = loss + cfg.grad_penalty * gp
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        self.updates += 1
        return {"loss": loss.item(), "loss_other": l_o.item(), "loss_canonical": l_c.item(),
                "grad_penalty": gp.item(), "d_other": d_o.mean().item(), "d_canonical": d_c.mean().item(),
                "noise": float(sd.mean()), "updates": float(self.updates)}

    @torch.no_grad()
    def score(self, x: np.ndarray) -> np.ndarray:
        x = _as_x(x, self.n_features)
        return self.net(torch.from_numpy(self._z(x))).squeeze(-1).numpy().astype(np.float32)

    def _arrays(self) -> dict[str, np.ndarray]:
        return {f"net.{k}": v.detach().numpy().copy() for k, v in self.net.state_dict().items()}

    def _load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        sd = {k[4:]: torch.from_numpy(np.asarray(v).copy()) for k, v in arrays.items() if k.startswith("net.")}
        load_state(self.net, sd, "the measure's network (measure.npz)")


class LSGANMeasure(_Discriminator):
    """LS-GAN discriminator, chi^2 (thesis eqs. 6.2, 6.5-6.6)."""

    method = "lsgan"

    def _loss_terms(self, d_other, d_canon):
        cfg = self.config
        return (d_other - cfg.target_other).square().mean(), (d_canon - cfg.target_canonical).square().mean()

    def optimum(self, p_canonical_density: np.ndarray, p_other_density: np.ndarray) -> np.ndarray:
        """The closed-form optimal D at densities p_H (canonical) and p (other), with the weights."""
        cfg = self.config
        wc, wo = cfg.canonical_weight * np.asarray(p_canonical_density), cfg.other_weight * np.asarray(p_other_density)
        return (cfg.target_canonical * wc + cfg.target_other * wo) / (wc + wo)

    def cost(self, x: np.ndarray) -> np.ndarray:
        cfg = self.config
        d = np.clip(self.score(x), cfg.target_canonical, cfg.target_other)
        mid = (cfg.target_canonical + cfg.target_other) / 2
        if cfg.cost_form == "hinge":
            d = np.maximum(d - mid, 0.0)
        return (0.5 * d * d).astype(np.float32)

    def p_canonical(self, x: np.ndarray) -> np.ndarray:
        cfg = self.config
        p = (cfg.target_other - self.score(x)) / (cfg.target_other - cfg.target_canonical)
        return np.clip(p, 0.0, 1.0).astype(np.float32)

    def divergence(self, canonical: np.ndarray, other: np.ndarray) -> float:
        """E_other[D^2] (thesis §6.2: the chi^2 divergence at the optimum)."""
        return float(np.mean(np.square(self.score(other))))


class KLMeasure(_Discriminator):
    """Logistic discriminator, KL (thesis eqs. 6.7-6.8)."""

    method = "kl"

    def _loss_terms(self, d_other, d_canon):
        sp = nn.functional.softplus
        return sp(-d_other).mean(), sp(d_canon).mean()

    def log_ratio(self, x: np.ndarray) -> np.ndarray:
        """(N,) log(p_other / p_canonical) estimated from D* = log(w_o p / (w_c p_H))."""
        cfg = self.config
        return self.score(x) - np.float32(np.log(cfg.other_weight / cfg.canonical_weight))

    def cost(self, x: np.ndarray) -> np.ndarray:
        return np.clip(self.score(x), -_KL_CLIP, _KL_CLIP).astype(np.float32)

    def p_canonical(self, x: np.ndarray) -> np.ndarray:
        return (1.0 / (1.0 + np.exp(np.clip(self.score(x), -50, 50)))).astype(np.float32)

    def divergence(self, canonical: np.ndarray, other: np.ndarray) -> float:
        """E_other[log p/p_H] (eq. 6.8: the KL divergence at the optimum)."""
        return float(np.mean(self.log_ratio(other)))


# --- MMD --------------------------------------------------------------------------------------

def _sqdist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)
    return np.maximum(d, 0.0)


def median_bandwidth(x: np.ndarray, y: np.ndarray | None = None, max_points: int = 2000,
                     seed: int = 0) -> float:
    """The median heuristic: the median pairwise distance of the pooled sample (>= 1e-6)."""
    z = np.asarray(x, np.float64) if y is None else np.concatenate([np.asarray(x, np.float64), np.asarray(y, np.float64)])
    if len(z) > max_points:
        z = z[np.random.default_rng(seed).choice(len(z), max_points, replace=False)]
    d = _sqdist(z, z)[np.triu_indices(len(z), 1)]
    return float(max(np.sqrt(np.median(d)) if d.size else 1.0, 1e-6))


def _rbf(a: np.ndarray, b: np.ndarray, bandwidth: float) -> np.ndarray:
    return np.exp(-_sqdist(a, b) / (2.0 * bandwidth * bandwidth))


def mmd2(x: np.ndarray, y: np.ndarray, bandwidth: float | None = None, unbiased: bool = True) -> float:
    """MMD^2 between samples x (n, F) and y (m, F) with an RBF kernel (Gretton et al. 2012).

    Args:
        x, y: the two samples (n, m >= 2 for the unbiased estimate).
        bandwidth: kernel width sigma in k(a, b) = exp(-|a - b|^2 / (2 sigma^2)); None = median
            heuristic on the pooled sample.
        unbiased: the U-statistic (can be slightly negative; ~0 for equal distributions), else
            the V-statistic (>= 0; exactly 0 for identical sets).
    """
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    bw = median_bandwidth(x, y) if bandwidth is None else float(bandwidth)
    kxx, kyy, kxy = _rbf(x, x, bw), _rbf(y, y, bw), _rbf(x, y, bw)
    n, m = len(x), len(y)
    if unbiased:
        if n < 2 or m < 2:
            raise ValueError("the unbiased MMD^2 needs at least two points per sample")
        return float((kxx.sum() - np.trace(kxx)) / (n * (n - 1)) + (kyy.sum() - np.trace(kyy)) / (m * (m - 1))
                     - 2.0 * kxy.mean())
    return float(kxx.mean() + kyy.mean() - 2.0 * kxy.mean())


class MMDMeasure(Measure):
    """MMD with an RBF kernel: no discriminator (thesis §6.3)."""

    method = "mmd"

    def __init__(self, n_features: int, config: MeasureConfig | None = None, **cfg: Any):
        super().__init__(n_features, config, **cfg)
        self.ref_canonical: np.ndarray | None = None
        self.ref_other = np.zeros((0, self.n_features), np.float32)
        self.bandwidth: float | None = self.config.bandwidth
        self.typical = 0.0

    def _subsample(self, z: np.ndarray) -> np.ndarray:
        m = self.config.max_reference
        return z if len(z) <= m else z[self._rng.choice(len(z), m, replace=False)]

    def update(self, canonical: np.ndarray, other: np.ndarray) -> dict[str, float]:
        canonical = _as_x(canonical, self.n_features, "canonical")
        other = _as_x(other, self.n_features, "other")
        if len(canonical) < 2 or len(other) < 2:
            raise ValueError("update needs at least two canonical and two other states")
        self._fix_scale(canonical)
        if self.ref_canonical is None:
            self.ref_canonical = self._subsample(self._z(canonical))
        self.ref_other = self._subsample(self._z(other))
        if self.bandwidth is None:  # from the canonical states alone: the same for every adversary
            self.bandwidth = median_bandwidth(self.ref_canonical, None, self.config.max_reference, self.config.seed)
        if self.typical == 0.0:
            k = _rbf(self.ref_canonical, self.ref_canonical, self.bandwidth)
            n = len(k)
            loo = (k.sum(1) - np.diag(k)) / (n - 1)  # each reference state's density from the others
            self.typical = max(float(np.quantile(loo, self.config.typical_quantile)), 1e-300)
        self.updates += 1
        # the statistic on 500-state subsamples: a progress figure, not worth the full kernels per step
        sc, so = (z[self._rng.choice(len(z), min(len(z), 500), replace=False)]
                  for z in (self.ref_canonical, self.ref_other))
        return {"mmd2": mmd2(sc, so, self.bandwidth), "bandwidth": float(self.bandwidth),
                "updates": float(self.updates)}

    def fit(self, canonical: np.ndarray, other: np.ndarray, steps: int = 1) -> dict[str, float]:
        """One update: MMD has nothing to train."""
        return self.update(canonical, other)

    def _densities(self, x: np.ndarray, other: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        if self.ref_canonical is None:
            raise RuntimeError("the measure has not seen canonical data yet: call update or fit first")
        z = self._z(_as_x(x, self.n_features))
        kc = _rbf(z, self.ref_canonical, self.bandwidth).mean(1)
        if not other:
            return kc, None
        ko = _rbf(z, self.ref_other, self.bandwidth).mean(1) if len(self.ref_other) else np.zeros(len(z))
        return kc, ko

    def score(self, x: np.ndarray) -> np.ndarray:
        kc, ko = self._densities(x)
        return (ko - kc).astype(np.float32)

    def cost(self, x: np.ndarray) -> np.ndarray:
        return self.score(x)

    def p_canonical(self, x: np.ndarray) -> np.ndarray:
        kc = self._densities(x, other=False)[0]
        return np.clip(kc / (2.0 * self.typical), 0.0, 1.0).astype(np.float32)

    def divergence(self, canonical: np.ndarray, other: np.ndarray) -> float:
        """Unbiased MMD^2 of the two sets (standardised, at the measure's bandwidth)."""
        if self.mean is None:
            raise RuntimeError("the measure has not seen canonical data yet: call update or fit first")
        return mmd2(self._z(_as_x(canonical, self.n_features)), self._z(_as_x(other, self.n_features)),
                    self.bandwidth)

    def _arrays(self) -> dict[str, np.ndarray]:
        if self.ref_canonical is None:
            return {}
        return {"ref_canonical": self.ref_canonical, "ref_other": self.ref_other,
                "bandwidth": np.float64(self.bandwidth), "typical": np.float64(self.typical)}

    def _load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        if "ref_canonical" in arrays:
            self.ref_canonical = np.asarray(arrays["ref_canonical"], np.float32)
            self.ref_other = np.asarray(arrays["ref_other"], np.float32)
            self.bandwidth = float(arrays["bandwidth"])
            self.typical = float(arrays["typical"])


_CLASSES = {"lsgan": LSGANMeasure, "kl": KLMeasure, "mmd": MMDMeasure}


def make_measure(method: str, n_features: int, **cfg: Any) -> Measure:
    """A fresh measure: `method` one of METHODS, `cfg` fields of `MeasureConfig`."""
    if method not in _CLASSES:
        raise UsageError(f"--method {method!r} is not a naturalness measure; use one of {', '.join(METHODS)}")
    fields = {f.name for f in dataclasses.fields(MeasureConfig)}
    bad = sorted(set(cfg) - fields)
    if bad:
        raise UsageError(f"unknown naturalness setting(s) {', '.join(bad)}; known: {', '.join(sorted(fields))}")
    return _CLASSES[method](n_features, MeasureConfig(**cfg))


def measure_from_state(state: dict[str, Any]) -> Measure:
    """Rebuild a measure from `Measure.state_dict()`."""
    cfg = dict(state["config"])
    m = make_measure(state["method"], int(state["n_features"]), **cfg)
    m.load_state_dict(state)
    return m


def save_measure(writer: ArtifactWriter, measure: Measure, name: str = "measure.npz") -> None:
    """Store `measure` in an artifact being written: arrays in `name`, the rest in meta["measure"]."""
    state = measure.state_dict()
    writer.save_npz(state.pop("arrays"), name)
    writer.meta["measure"] = {**state, "file": name}


def load_measure(path: str | os.PathLike, what: str = "--naturalness", kind: str | Sequence[str] | None = None,
                 schema: int | None = None) -> Measure:
    """The measure stored by `save_measure` in the artifact at `path` (any kind unless `kind`;
    `schema`: the newest schema of that kind this code reads)."""
    art = load_artifact(Path(path), kind, schema, what=what)
    meta = art.meta.get("measure")
    if not isinstance(meta, dict) or "file" not in meta:
        raise UsageError(f"{what} {path} holds no naturalness measure; give a rigid-naturalness artifact")
    state = {k: v for k, v in meta.items() if k != "file"}
    n = art.need("meta.measure.n_features", int)
    state["arrays"] = arrays = art.load_npz(art.need("meta.measure.file", str))
    shapes: dict[str, tuple] = {}
    if "mean" in arrays:  # a fitted measure's standardisation, one entry per feature
        shapes.update(mean=(n,), std=(n,), raw_std=(n,))
    if "ref_canonical" in arrays:  # MMD's reference samples of standardised features
        shapes.update(ref_canonical=(None, n), ref_other=(None, n))
    check_arrays(arrays, shapes, art.path / meta["file"])
    with art.reading("meta.measure"):
        return measure_from_state(state)


# --- key features -----------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class KeySpec:
    """Which columns of the human observation are key features: `state` columns as they are,
    `velocity` columns as (next - now) per step; `derived(obs) -> (..., k)` adds computed ones."""

    state: tuple[tuple[str, int], ...]
    velocity: tuple[tuple[str, int], ...]
    derived: tuple[str, ...] = ()
    derive: Callable[[np.ndarray], np.ndarray] | None = None
    derived_velocity: bool = False


def _cols(prefix: str, start: int, n: int, names: Sequence[str] | None = None) -> tuple[tuple[str, int], ...]:
    names = names if names is not None else [str(i) for i in range(n)]
    return tuple((f"{prefix}_{s}", start + i) for i, s in enumerate(names))


_ITCH_JOINTS = ("pecs_x", "pecs_y", "pecs_z", "shoulder_x", "shoulder_y", "shoulder_z", "elbow", "forearm_roll",
                "wrist_x", "wrist_y")
_XYZ = ("x", "y", "z")

KEY_FEATURES: dict[str, KeySpec] = {
    "hrirobust/ItchScratching-v0": KeySpec(
        state=(_cols("tool_pos", 0, 3, _XYZ) + _cols("tool_orient", 3, 4, "wxyz") + _cols("joint", 13, 10, _ITCH_JOINTS)
               + _cols("shoulder_pos", 23, 3, _XYZ) + _cols("elbow_pos", 26, 3, _XYZ) + _cols("wrist_pos", 29, 3, _XYZ)
               + (("force_on_human", 32), ("force_at_target", 33))),
        velocity=_cols("vel_tool_pos", 0, 3, _XYZ) + _cols("vel_joint", 13, 10, _ITCH_JOINTS)),
    "hrirobust/AssistiveReacher-v0": KeySpec(
        state=_cols("human_pos", 0, 2, "xy") + (("contact", 6),),
        velocity=_cols("vel_human_pos", 0, 2, "xy"),
        derived=("fingertip_x", "fingertip_y"),
        derive=lambda o: o[..., 4:6] + o[..., 0:2],
        derived_velocity=True),
    "hrirobust/Feeding-v0": KeySpec(
        state=_cols("spoon_pos", 3, 3, _XYZ) + _cols("head_joint", 0, 3, _XYZ) + (("force_on_human", 9),),
        velocity=_cols("vel_spoon_pos", 3, 3, _XYZ) + _cols("vel_head_joint", 0, 3, _XYZ)),
}


def _spec(env_id: str) -> KeySpec:
    if env_id not in KEY_FEATURES:
        raise UsageError(f"no naturalness key features for env {env_id!r}; RIGID supports "
                         f"{', '.join(KEY_FEATURES)}")
    return KEY_FEATURES[env_id]


def key_feature_names(env_id: str) -> tuple[str, ...]:
    """Names of the key features of `env_id`, in column order."""
    s = _spec(env_id)
    names = [n for n, _ in s.state] + list(s.derived) + [n for n, _ in s.velocity]
    if s.derived_velocity:
        names += [f"vel_{n}" for n in s.derived]
    return tuple(names)


def key_features_from_obs(env_id: str, human_obs: np.ndarray, human_next_obs: np.ndarray) -> np.ndarray:
    """(..., F) float32 key features from the human's observation before and after each step."""
    s = _spec(env_id)
    o, o2 = np.asarray(human_obs, np.float32), np.asarray(human_next_obs, np.float32)
    if o.shape != o2.shape:
        raise ValueError(f"human_obs {o.shape} and human_next_obs {o2.shape} differ")
    need = 1 + max(c for _, c in s.state + s.velocity)
    if o.shape[-1] < need:
        raise UsageError(f"the human observation has {o.shape[-1]} dims but {env_id}'s key features need {need}; "
                         "the trajectories are not from this env")
    parts = [o[..., [c for _, c in s.state]]]
    if s.derive is not None:
        parts.append(s.derive(o))
    vel = [c for _, c in s.velocity]
    parts.append(o2[..., vel] - o[..., vel])
    if s.derived_velocity and s.derive is not None:
        parts.append(s.derive(o2) - s.derive(o))
    return np.concatenate(parts, -1).astype(np.float32)


def key_features(trajs: PairTrajectories) -> np.ndarray:
    """(N_real_steps, F) key features of every real step of a two-agent rollout artifact."""
    x = key_features_from_obs(trajs.env_id, trajs.human_obs, trajs.human_next_obs)
    return np.ascontiguousarray(x[trajs.mask])


def state_cost_fn(measure: Measure, env_id: str) -> Callable[..., np.ndarray]:
    """`fn(obs, action, next_obs, features) -> (N,)` the measure's cost of the human's transitions
    (the `RewardFn` signature, on the human agent's observations)."""
    names = key_feature_names(env_id)
    if len(names) != measure.n_features:
        raise UsageError(f"the measure has {measure.n_features} features but {env_id} has {len(names)}; "
                         "train it on this env's trajectories")

    def fn(obs, action, next_obs, features=None):
        return measure.cost(key_features_from_obs(env_id, obs, next_obs))

    return fn


def check_compatible(canonical: PairTrajectories, other: PairTrajectories, what: str = "--other") -> None:
    """UsageError unless `other` is from the same env as `canonical`, with the same observations."""
    if other.env_id != canonical.env_id:
        raise UsageError(f"{what} is from {other.env_id} but the canonical data is from {canonical.env_id}; "
                         "give trajectories of the same env")
    if other.human_obs.shape[-1] != canonical.human_obs.shape[-1]:
        raise UsageError(f"{what} has human observations of {other.human_obs.shape[-1]} dims, the canonical "
                         f"data {canonical.human_obs.shape[-1]}; give trajectories of the same env settings")


# --- the rigid-naturalness verb ---------------------------------------------------------------

@dataclasses.dataclass
class NaturalnessConfig:
    """Settings of `rigid-naturalness` (`score_naturalness`)."""

    method: str = "lsgan"
    """lsgan, kl or mmd."""
    steps: int = 500
    """Discriminator updates (MMD: one)."""
    heldout: float = 0.25
    """Fraction of each set's episodes kept out of training and scored (at least one episode of a
    set of two or more; a one-episode set is scored in-sample)."""
    baseline_noise: float = 1.0
    """Without --other: the measure is trained against the canonical states jittered by Gaussian
    noise of this many canonical standard deviations per feature (a sanity baseline)."""
    seed: int = 0
    measure: MeasureConfig = dataclasses.field(default_factory=MeasureConfig)
    """The measure's settings (`--set measure.noise_scale=0`); its seed is `seed`."""

    def __post_init__(self):
        if self.method not in METHODS:
            raise UsageError(f"--method {self.method!r} is not a naturalness measure; use one of {', '.join(METHODS)}")
        check_positive(self, "steps", "baseline_noise")
        if not 0.0 <= self.heldout < 1.0:
            raise UsageError(f"config key 'heldout' = {self.heldout} must be in [0, 1)")
        check_seed(self.seed)


def _split(n: int, frac: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(train, heldout) episode indices; heldout empty for one episode or frac 0."""
    k = 0 if n < 2 or frac <= 0 else min(n - 1, max(1, int(round(frac * n))))
    perm = rng.permutation(n)
    return np.sort(perm[k:]), np.sort(perm[:k])


def _states(trajs: PairTrajectories, episodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Key features of the real steps of `episodes`, and the episode of each state."""
    x = key_features_from_obs(trajs.env_id, trajs.human_obs[episodes], trajs.human_next_obs[episodes])
    mask = trajs.mask[episodes]
    ep = np.broadcast_to(episodes[:, None], mask.shape)
    return np.ascontiguousarray(x[mask]), ep[mask]


def score_naturalness(cfg: NaturalnessConfig, canonical_path: str | os.PathLike, out: str | os.PathLike,
                      other_path: str | os.PathLike | None = None) -> dict[str, Any]:
    """Train a measure on canonical vs other states and score held-out episodes of both.

    Writes a "rigid-naturalness" artifact: the measure (`measure.npz`, `load_measure` reads it)
    and `scores.npz` (p_canonical, cost and episode of every scored state of each set).

    Returns:
        The metrics: naturalness of the held-out canonical and other states, mean costs, the
        divergence estimate, and counts.
    """
    from hrirobust.core.trajectories import load_pair_trajectories

    canon = load_pair_trajectories(canonical_path, "--canonical")
    names = key_feature_names(canon.env_id)  # an env without key features is refused here
    other = None
    if other_path is not None:
        other = load_pair_trajectories(other_path, "--other")
        check_compatible(canon, other)
    key_features_from_obs(canon.env_id, canon.human_obs[:1, :1], canon.human_next_obs[:1, :1])  # obs size check
    rng = np.random.default_rng(cfg.seed)
    c_train, c_held = _split(len(canon), cfg.heldout, rng)
    xc, _ = _states(canon, c_train)
    xc_held, ep_c = _states(canon, c_held) if c_held.size else _states(canon, c_train)
    if other is not None:
        o_train, o_held = _split(len(other), cfg.heldout, rng)
        xo, _ = _states(other, o_train)
        xo_held, ep_o = _states(other, o_held) if o_held.size else _states(other, o_train)
        baseline = "trajectories"
    else:
        sd = xc.std(0)
        xo = (xc + cfg.baseline_noise * sd * rng.standard_normal(xc.shape)).astype(np.float32)
        xo_held = (xc_held + cfg.baseline_noise * sd * rng.standard_normal(xc_held.shape)).astype(np.float32)
        ep_o = ep_c
        baseline = "noise"
    if len(xc) < 2 or len(xo) < 2:
        raise UsageError("--canonical/--other: need at least two real steps in each set to train a measure")
    mcfg = dataclasses.replace(cfg.measure, seed=cfg.seed)
    measure = make_measure(cfg.method, len(names), **dataclasses.asdict(mcfg))
    from hrirobust.core.device import torch_threads

    with torch_threads(1):
        stats = measure.fit(xc, xo, cfg.steps)
        pc, po = measure.p_canonical(xc_held), measure.p_canonical(xo_held)
        cc, co = measure.cost(xc_held), measure.cost(xo_held)
        div = measure.divergence(xc_held, xo_held) if len(xc_held) > 1 and len(xo_held) > 1 else float("nan")
    metrics = {
        "method": cfg.method, "env": canon.env_id, "baseline": baseline, "n_features": len(names),
        "canonical_states": int(len(xc)), "other_states": int(len(xo)),
        "scored_canonical_states": int(len(xc_held)), "scored_other_states": int(len(xo_held)),
        "naturalness_canonical": round(float((pc > 0.5).mean()), 4),
        "naturalness_other": round(float((po > 0.5).mean()), 4),
        "cost_canonical_mean": round(float(cc.mean()), 5), "cost_other_mean": round(float(co.mean()), 5),
        "divergence": round(div, 5) if np.isfinite(div) else None,
        **{f"final_{k}": round(float(v), 5) for k, v in stats.items() if k != "updates"},
    }
    inputs = [canonical_path] + ([other_path] if other_path is not None else [])
    with write_artifact(out, KIND, SCHEMA, config=cfg, inputs=inputs) as w:
        save_measure(w, measure)
        w.save_npz({"canonical_p": pc, "canonical_cost": cc, "canonical_episode": ep_c,
                    "other_p": po, "other_cost": co, "other_episode": ep_o}, "scores.npz")
        w.meta.update(env_id=canon.env_id, env_kwargs=canon.env_kwargs, feature_names=list(names),
                      baseline=baseline, canonical_train_episodes=c_train.tolist(),
                      canonical_scored_episodes=(c_held if c_held.size else c_train).tolist())
        w.metrics.update(metrics)
    return metrics
