"""Small statistics shared by the experiments' reports: paired tests over seeds or repetitions.

`sign_flip_test` is the exact paired permutation test (one-sided, the reports of `ird-experiment`);
`paired_t_test` is Student's paired t-test (two-sided, exact for integer degrees of freedom, no
SciPy), which PALM's table reads its orderings at (with five seeds the sign-flip test cannot go
below 2 / 32 two-sided).
"""

from __future__ import annotations

import math

import numpy as np

EXACT_SIGN_FLIP_MAX = 40
"""Up to this many pairs the sign-flip p-value is exact (meet in the middle: 2 x 2^(n/2) sums)."""


def sign_flip_test(diff: np.ndarray, draws: int = 20000, seed: int = 0) -> float:
    """One-sided paired permutation p-value for mean(diff) < 0: the fraction of the 2^n sign
    patterns of |diff| whose mean is <= the observed one.

    Exact for n <= `EXACT_SIGN_FLIP_MAX`: the n pairs are split into two halves, the 2^a and
    2^b signed sums of each half are enumerated (vectorised), and the patterns whose total is
    <= the observed sum are counted by a sorted search, so 30 pairs cost 2 x 2^15 sums instead
    of 2^30 patterns. Past that, Monte Carlo over `draws` random flips (the observed one
    counted)."""
    diff = np.asarray(diff, dtype=float)
    n = len(diff)
    if n == 0:
        return float("nan")
    mag = np.abs(diff)
    obs = diff.sum()
    tol = 1e-9 * max(1.0, float(mag.sum()))  # patterns equal to the observed one count as <=
    if n <= EXACT_SIGN_FLIP_MAX:
        a, b = mag[: n // 2], mag[n // 2:]

        def sums(x):
            signs = ((np.arange(2 ** len(x))[:, None] >> np.arange(len(x))) & 1) * 2 - 1
            return (signs * x).sum(1)

        left, right = sums(a), np.sort(sums(b))
        count = np.searchsorted(right, obs + tol - left, side="right").sum()
        return float(count / 2.0 ** n)
    signs = np.random.default_rng(seed).choice([-1.0, 1.0], size=(draws, n))
    totals = (signs * mag).sum(1)
    return float(((totals <= obs + tol).sum() + 1) / (draws + 1))


def t_two_sided_p(t: float, df: int) -> float:
    """P(|T| >= |t|) for Student's t with integer `df` (Abramowitz & Stegun 26.7.3-4, closed form)."""
    if df < 1:
        return float("nan")
    if not math.isfinite(t):
        return 0.0
    theta = math.atan(abs(t) / math.sqrt(df))
    s, c2 = math.sin(theta), math.cos(theta) ** 2
    if df % 2 == 1:
        term, acc = s * math.cos(theta), 0.0
        for k in range(1, (df - 1) // 2 + 1):  # cos + 2/3 cos^3 + (2 4)/(3 5) cos^5 ... up to cos^(df-2)
            acc += term
            term *= c2 * (2 * k) / (2 * k + 1)
        inside = (2 / math.pi) * (theta + acc)
    else:
        term, acc = 1.0, 0.0
        for k in range(1, df // 2 + 1):  # 1 + 1/2 cos^2 + (1 3)/(2 4) cos^4 ... up to cos^(df-2)
            acc += term
            term *= c2 * (2 * k - 1) / (2 * k)
        inside = s * acc
    return float(min(1.0, max(0.0, 1.0 - inside)))


def paired_t_test(diff: np.ndarray) -> float:
    """Two-sided p-value of Student's paired t-test that mean(diff) is 0 (nan below 2 pairs; 0 or 1
    when every difference is equal)."""
    d = np.asarray(diff, dtype=float)
    n = len(d)
    if n < 2:
        return float("nan")
    sd = float(d.std(ddof=1))
    if sd == 0.0:
        return 1.0 if float(d.mean()) == 0.0 else 0.0
    return t_two_sided_p(float(d.mean()) / (sd / math.sqrt(n)), n - 1)


ALPHA = 0.05
"""The significance level every report's "holds" reads at."""


def paired_summary(diff: np.ndarray) -> dict:
    """The reports' paired test of per-seed (or per-replicate) differences `diff`, where a positive
    difference favours the ordering: n, mean and std (population) of the differences, how many are
    positive, the paired t-test's two-sided p, the sign-flip test's two-sided p, and whether the
    ordering holds (mean > 0 and t's p < `ALPHA`)."""
    diff = np.asarray(diff, dtype=float)
    p_t = paired_t_test(diff)
    p_flip = min(1.0, 2 * min(sign_flip_test(diff), sign_flip_test(-diff))) if len(diff) else float("nan")
    return {"n": len(diff), "diff_mean": round(float(diff.mean()), 4), "diff_std": round(float(diff.std()), 4),
            "positive": int((diff > 0).sum()), "p_t": round(p_t, 4), "p_sign_flip": round(p_flip, 4),
            "holds": bool(diff.mean() > 0 and p_t < ALPHA)}
