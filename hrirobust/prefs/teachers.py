"""Simulated teachers: label pairs of trajectories from their true per-step rewards.

One interface for every noise kind (B-Pref semantics, Lee et al. 2021), so an oracle, a noisy
teacher and (one day) a person at the keyboard are interchangeable::

    answer = teacher.respond(rewards_a, rewards_b, mask_a, mask_b, rng, mean_return=m)
    answer.label   # (m,) probability that b is preferred: 0, 1, or 0.5 (equally preferable)
    answer.keep    # (m,) False where the teacher skipped the query

Order of operations, as in B-Pref's `get_label`: skip on the undiscounted returns; the "equal"
margin on the undiscounted returns; the preference on the (myopically) discounted returns, either
rational (beta = inf) or sampled from softmax(beta * [R_a, R_b]); then mistakes flip the label
with probability eps; equal pairs get the soft label last. Skip and equal thresholds are fractions
of the mean true return of the labelled trajectories (B-Pref scales them by the mean segment
return). For an env whose returns are negative (Reacher), the threshold is negative too:
skip drops pairs whose better return is at or below `skip_threshold * mean_return`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hrirobust.core.config import preset as lookup_preset
from hrirobust.core.errors import UsageError

KINDS = ("oracle", "stochastic", "myopic", "skip", "mistakes", "equal")


@dataclasses.dataclass(frozen=True)
class Answer:
    """A teacher's answers to m queries."""

    label: np.ndarray
    """(m,) float32 probability that the second trajectory of each pair is preferred."""
    keep: np.ndarray
    """(m,) bool; False where the query was skipped."""


@dataclasses.dataclass(frozen=True)
class Teacher:
    """A B-Pref simulated teacher. Defaults are the oracle (perfectly rational, no noise)."""

    kind: str = "oracle"
    """Name of the noise kind, for the record (oracle, stochastic, myopic, skip, mistakes, equal)."""
    beta: float = math.inf
    """Rationality: labels are sampled from softmax(beta * returns); inf is the rational oracle."""
    gamma: float = 1.0
    """Myopic discount: step k of H is weighted gamma^(H-1-k), so recent steps count more."""
    skip_threshold: float | None = None
    """Skip a pair when max(R_a, R_b) <= skip_threshold * mean_return; None never skips."""
    equal_threshold: float = 0.0
    """Soft label 0.5 when |R_a - R_b| < equal_threshold * |mean_return|; 0 disables."""
    mistake_eps: float = 0.0
    """Flip the label with this probability."""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise UsageError(f"--teacher {self.kind!r} is not one of {', '.join(KINDS)}")
        if not self.beta > 0:
            raise UsageError(f"--beta {self.beta} must be > 0 (inf is the rational oracle)")
        if not 0 < self.gamma <= 1:
            raise UsageError(f"--gamma {self.gamma} must be in (0, 1]")
        if not 0 <= self.mistake_eps <= 1:
            raise UsageError(f"--mistake-eps {self.mistake_eps} must be in [0, 1]")
        if self.equal_threshold < 0:
            raise UsageError(f"--equal-threshold {self.equal_threshold} must be >= 0")

    @property
    def stochastic(self) -> bool:
        return math.isfinite(self.beta) or self.mistake_eps > 0

    @property
    def name(self) -> str:
        """What the teacher is, from its parameters rather than the kind it was made from:
        `--teacher oracle --beta 1` is "stochastic (beta 1)"; noise kinds combine with "+"."""
        parts = [f"{k} ({p} {v:g})" for k, p, v, on in (
            ("stochastic", "beta", self.beta, math.isfinite(self.beta)),
            ("myopic", "gamma", self.gamma, self.gamma < 1),
            ("skip", "skip_threshold", self.skip_threshold or 0.0, self.skip_threshold is not None),
            ("mistakes", "mistake_eps", self.mistake_eps, self.mistake_eps > 0),
            ("equal", "equal_threshold", self.equal_threshold, self.equal_threshold > 0)) if on]
        return " + ".join(parts) or "oracle"

    def respond(self, rewards_a: np.ndarray, rewards_b: np.ndarray, mask_a: np.ndarray,
                mask_b: np.ndarray, rng: np.random.Generator, mean_return: float = 0.0) -> Answer:
        """Label m pairs (a, b) from their per-step true rewards.

        Args:
            rewards_a, rewards_b: (m, T) per-step true rewards (padding is ignored via the masks).
            mask_a, mask_b: (m, T) True on real steps.
            rng: the only source of randomness (same generator state, same answers).
            mean_return: mean true return of the labelled trajectories (threshold scale).
        """
        ra = np.where(mask_a, rewards_a, 0.0).sum(axis=1)  # (m,)
        rb = np.where(mask_b, rewards_b, 0.0).sum(axis=1)
        keep = np.ones(ra.shape, bool)
        if self.skip_threshold is not None:
            keep = np.maximum(ra, rb) > self.skip_threshold * mean_return
        equal = np.abs(ra - rb) < self.equal_threshold * abs(mean_return)
        da = myopic_returns(rewards_a, mask_a, self.gamma)
        db = myopic_returns(rewards_b, mask_b, self.gamma)
        if math.isfinite(self.beta):
            p = 1.0 / (1.0 + np.exp(-self.beta * (db - da)))  # softmax(beta*[Ra, Rb])[1]
            label = (rng.random(p.shape) < p).astype(np.float32)
        else:
            label = np.where(db > da, 1.0, np.where(db < da, 0.0, 0.5)).astype(np.float32)
        if self.mistake_eps > 0:
            flip = rng.random(label.shape) < self.mistake_eps
            label = np.where(flip, 1.0 - label, label).astype(np.float32)
        label = np.where(equal, 0.5, label).astype(np.float32)
        return Answer(label=label, keep=keep)


def myopic_returns(rewards: np.ndarray, mask: np.ndarray, gamma: float) -> np.ndarray:
    """(m,) returns with step k of an episode of length H weighted gamma^(H-1-k)."""
    lengths = mask.sum(axis=1)  # (m,)
    k = np.arange(rewards.shape[1])[None, :]
    power = np.clip(lengths[:, None] - 1 - k, 0, None)
    w = np.where(mask, float(gamma) ** power, 0.0)
    return (w * rewards).sum(axis=1)


PRESETS: dict[str, dict] = {
    "oracle": {},
    "stochastic": {"beta": 1.0},
    "myopic": {"gamma": 0.99},
    "skip": {"skip_threshold": 0.1},
    "mistakes": {"mistake_eps": 0.1},
    "equal": {"equal_threshold": 0.1},
}
"""Thesis presets (Stochastic beta 1, Myopic gamma 0.99, Mistakes eps 0.1) and B-Pref's 0.1
fractions for skip and equal."""


def make_teacher(kind: str, beta: float | None = None, gamma: float | None = None,
                 skip_threshold: float | None = None, equal_threshold: float | None = None,
                 mistake_eps: float | None = None) -> Teacher:
    """A teacher of `kind`, with its preset parameters overridden by any given ones."""
    if kind not in KINDS:
        raise UsageError(f"--teacher {kind!r} is not one of {', '.join(KINDS)}")
    params = lookup_preset(PRESETS, kind, "--teacher")
    given = {"beta": beta, "gamma": gamma, "skip_threshold": skip_threshold,
             "equal_threshold": equal_threshold, "mistake_eps": mistake_eps}
    params.update({k: v for k, v in given.items() if v is not None})
    return Teacher(kind=kind, **params)
