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

One concern, the measures: over ~450 lines as one interface and its three implementations, read
top to bottom. Which features they see per env is `hrirobust.rigid.features`; the
`rigid-naturalness` verb is `hrirobust.rigid.naturalness`.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from hrirobust.core.artifacts import ArtifactWriter, check_arrays, load_artifact, load_state
from hrirobust.core.config import check_positive, check_seed
from hrirobust.core.errors import UsageError
from hrirobust.core.nets import mlp

__all__ = [
    "METHODS", "MeasureConfig", "Measure", "LSGANMeasure", "KLMeasure", "MMDMeasure",
    "make_measure", "measure_from_state", "save_measure", "load_measure", "mmd2", "median_bandwidth",
]

METHODS = ("lsgan", "kl", "mmd")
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
    def fix_scale(self, canonical: np.ndarray) -> None:
        """Standardise inputs by the canonical states' per-feature mean and std (once; every
        update does it too), so that `cost` can be asked before the first update."""
        self._fix_scale(np.asarray(canonical, dtype=np.float32))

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
    return mlp(n_in, hidden, 1, act=lambda: nn.LeakyReLU(0.2))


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
