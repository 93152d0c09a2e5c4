"""The mathematics of the natural-adversarial frontier (thesis §6.4, Algorithms 5 and 6).

Pure numpy, no training: the frontier runner calls these on the (lambda, naturalness,
adversarialness) of finished adversary runs.

* `largest_jump`: LARGEST-JUMP (Alg. 6). Of naturalness values sorted by lambda, for each position
  i the lowest value in the window of `window` values ending at i and the highest in the window
  starting at i; the position with the largest (highest - lowest) names the two lambdas to refine
  between. The printed pseudo-code builds its second list in reverse and indexes from 1 in places;
  we read it with both lists aligned on i (what its text says it does: "identify the two values,
  adjacent or not, that have the largest gap between them"). Its loop over i runs from the end
  with a strict `>`, so on ties the largest i wins; so here (gaps within 1e-12 count as ties).
* `next_lambdas`: one round of Alg. 5: k lambdas evenly spaced in log space, over
  [lambda_min, lambda_max] in the first round and between LARGEST-JUMP's pair afterwards. Alg. 5
  spaces them over the closed interval, which re-runs the two lambdas it refines between; by
  default we place k new ones strictly inside (`endpoints=True` gives the literal version).
* `pareto_mask`, `pareto_front`: the non-dominated points when both naturalness x and
  adversarialness y are to be maximised (an adversary that is more natural and at least as
  harmful dominates).
* `frontier_auc`: the robustness score (lower is more robust). With `kind="staircase"` (default)
  it is the integral over x in [0, 1] of f(x) = max{y_i : x_i >= x} (0 where no point is that
  natural): the worst adversarialness found at naturalness at least x, which equals the area
  dominated by the points with reference (0, 0) (their hypervolume). It depends on the Pareto
  points only, never decreases when a point is added, and is 1 only when a fully natural adversary
  is fully adversarial. `kind="linear"` joins consecutive Pareto points with straight lines (the
  thesis' "connect the outermost points"; never below the staircase) and keeps the staircase's
  flat part left of the least natural point and zero right of the most natural one.
* `adversarialness`: y = negative robot return mapped to [0, 1] over a fixed range and clipped:
  0 at `natural_return` (the return of the robot with the canonical human), 1 at `worst_return`
  (a worst-case reference). The thesis normalises -R over [200, 1400] for its itch task; a
  comparison of robots must use one range for all of them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = [
    "LAMBDA_MIN", "LAMBDA_MAX", "log_spaced", "largest_jump", "next_lambdas", "pareto_mask",
    "pareto_front", "frontier_auc", "adversarialness",
]

LAMBDA_MIN = 1e-5
LAMBDA_MAX = 10.0
"""The lambda range the thesis sweeps (§6.4)."""


def log_spaced(lo: float, hi: float, k: int, endpoints: bool = True) -> np.ndarray:
    """k values evenly spaced in log space over [lo, hi] (or strictly inside it).

    Args:
        lo, hi: positive bounds, lo < hi (lo == hi gives k copies).
        k: how many values (>= 1; with endpoints and k == 1, the geometric midpoint).
        endpoints: include lo and hi; False places k points strictly between them.
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    if not (lo > 0 and hi > 0):
        raise ValueError(f"lambda bounds must be > 0, got {lo}, {hi}")
    a, b = np.log(lo), np.log(hi)
    if endpoints and k > 1:
        e = np.linspace(a, b, k)
    else:
        e = np.linspace(a, b, k + 2)[1:-1]
    return np.exp(e)


def largest_jump(naturalness: Sequence[float], lambdas: Sequence[float],
                 window: int = 2) -> tuple[float, float]:
    """LARGEST-JUMP (thesis Alg. 6): the two lambdas between which naturalness rises the most.

    Args:
        naturalness: (n,) naturalness of each run, n >= 2.
        lambdas: (n,) the lambda of each run (any order; sorted here, ties kept in given order).
        window: the sliding window L (>= 2; L = 1 compares each value with itself).

    Returns:
        (lambda_lo, lambda_hi), lambda_lo <= lambda_hi, the lambdas of the lowest value in the
        window ending at the chosen position and of the highest in the window starting there.
    """
    s = np.asarray(naturalness, float).ravel()
    lam = np.asarray(lambdas, float).ravel()
    if s.shape != lam.shape:
        raise ValueError(f"naturalness {s.shape} and lambdas {lam.shape} differ in size")
    if s.size < 2:
        raise ValueError("LARGEST-JUMP needs at least two runs")
    if window < 2:
        raise ValueError(f"window must be >= 2, got {window}")
    order = np.argsort(lam, kind="stable")
    s, lam = s[order], lam[order]
    n = s.size
    # window minima ending at i, maxima starting at i; np.argmin/argmax take the first index on ties
    pad_lo = np.concatenate([np.full(window - 1, np.inf), s])
    pad_hi = np.concatenate([s, np.full(window - 1, -np.inf)])
    win_lo = np.lib.stride_tricks.sliding_window_view(pad_lo, window)  # row i: s[i-L+1 .. i]
    win_hi = np.lib.stride_tricks.sliding_window_view(pad_hi, window)  # row i: s[i .. i+L-1]
    lo_idx = np.arange(n) - (window - 1) + win_lo.argmin(1)
    hi_idx = np.arange(n) + win_hi.argmax(1)
    gap = s[hi_idx] - s[lo_idx]
    # the largest i among the ties, as Alg. 6's loop from the end; gaps within 1e-12 are ties, so
    # that 0.8 - 0.1 and 0.9 - 0.2 tie as they do on paper
    i = int(np.flatnonzero(gap >= gap.max() - 1e-12)[-1])
    return float(lam[lo_idx[i]]), float(lam[hi_idx[i]])


def next_lambdas(naturalness: Sequence[float], lambdas: Sequence[float], k: int = 6,
                 lam_min: float = LAMBDA_MIN, lam_max: float = LAMBDA_MAX, window: int = 2,
                 endpoints: bool = False) -> np.ndarray:
    """The k lambdas of the next round of Alg. 5 for one seed's history.

    Args:
        naturalness, lambdas: the history so far (empty for the first round).
        k: lambdas per round.
        lam_min, lam_max: the first round's range.
        window: LARGEST-JUMP's window.
        endpoints: in later rounds, include LARGEST-JUMP's two lambdas (literal Alg. 5, which
            re-runs them); by default the k are strictly between them.
    """
    if len(lambdas) == 0:
        return log_spaced(lam_min, lam_max, k, endpoints=True)
    if len(lambdas) == 1:
        raise ValueError("a history of one run has no jump to refine; run a full first round")
    lo, hi = largest_jump(naturalness, lambdas, window)
    if lo == hi:
        # naturalness rises nowhere (flat at its ends, or falling): LARGEST-JUMP's window collapses
        # to one lambda, and the round would ask for it k times; refine next to it instead
        lam = np.unique(np.asarray(lambdas, float))
        below, above = lam[lam < lo], lam[lam > hi]
        if below.size:
            lo = float(below[-1])
        elif above.size:
            hi = float(above[0])
    return log_spaced(lo, hi, k, endpoints=endpoints)


def _xy(x: Sequence[float], y: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    if x.shape != y.shape:
        raise ValueError(f"x {x.shape} and y {y.shape} differ in size")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("naturalness and adversarialness must be finite")
    return x, y


def pareto_mask(x: Sequence[float], y: Sequence[float]) -> np.ndarray:
    """(n,) True where no other point has x' >= x and y' >= y with one of them strict.

    Both naturalness x and adversarialness y are maximised. Exact duplicates are all kept.
    """
    x, y = _xy(x, y)
    ge = (x[None, :] >= x[:, None]) & (y[None, :] >= y[:, None])
    gt = (x[None, :] > x[:, None]) | (y[None, :] > y[:, None])
    return ~(ge & gt).any(1)


def pareto_front(x: Sequence[float], y: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """The Pareto points sorted by x ascending (so y descending), duplicates removed."""
    x, y = _xy(x, y)
    m = pareto_mask(x, y)
    pts = np.unique(np.stack([x[m], y[m]], 1), axis=0)  # sorted by x, then y
    return pts[:, 0], pts[:, 1]


def frontier_auc(x: Sequence[float], y: Sequence[float], kind: str = "staircase",
                 upto: float | None = None) -> float:
    """Area under the natural-adversarial frontier over naturalness in [0, 1] (module docstring).

    Args:
        x: (n,) naturalness in [0, 1] (values outside are clipped).
        y: (n,) adversarialness in [0, 1] (clipped).
        kind: "staircase" (hypervolume of the points w.r.t. (0, 0)) or "linear".
        upto: staircase only: the area over naturalness in [0, upto] alone, so that frontiers
            that stop at different naturalness compare over a range they all reach.

    Returns:
        The area in [0, 1]; 0 for no points.
    """
    x, y = _xy(x, y)
    if x.size == 0:
        return 0.0
    xs, ys = pareto_front(np.clip(x, 0, 1), np.clip(y, 0, 1))
    # left of every point the staircase is the largest y; between x_{i-1} and x_i it is y_i
    edges = np.concatenate([[0.0], xs])
    if upto is not None:
        if kind != "staircase":
            raise ValueError("upto applies to the staircase AUC only")
        edges = np.minimum(edges, float(upto))
    widths = np.diff(edges)
    stair = float((widths * ys).sum())
    if kind == "staircase":
        return stair
    if kind == "linear":
        return float(xs[0] * ys[0] + (np.diff(xs) * (ys[:-1] + ys[1:]) / 2).sum())
    raise ValueError(f"kind must be 'staircase' or 'linear', got {kind!r}")


def adversarialness(robot_return: float | np.ndarray, natural_return: float,
                    worst_return: float) -> float | np.ndarray:
    """Negative robot return normalised to [0, 1]: clip((natural - R) / (natural - worst), 0, 1).

    Args:
        robot_return: the robot's mean episode return with the adversary (scalar or array).
        natural_return: the return that maps to 0 (the robot with the canonical human).
        worst_return: the return that maps to 1 (a worst-case reference), < natural_return.
    """
    if not worst_return < natural_return:
        raise ValueError(f"worst_return ({worst_return}) must be below natural_return ({natural_return})")
    y = np.clip((natural_return - np.asarray(robot_return, float)) / (natural_return - worst_return), 0.0, 1.0)
    return float(y) if y.ndim == 0 else y
