"""The mathematics of the natural-adversarial frontier (thesis §6.4, Algorithms 5 and 6).

Pure numpy, no training: the frontier runner calls these on the (lambda, naturalness,
adversarialness) of finished adversary runs.

* `distinct_history`: a seed's history as one point per distinct lambda (lambdas equal at relative
  tolerance `LAMBDA_RTOL` = 1e-9 are one; the point has the mean naturalness of its runs).
* `largest_jump`: LARGEST-JUMP (Alg. 6) on the distinct history. Of naturalness values sorted by
  lambda, for each position i the lowest value in the window of `window` values ending at i and
  the highest in the window starting at i; the position with the largest (highest - lowest) names
  the two lambdas. The printed pseudo-code builds its second list in reverse and indexes from 1 in
  places; we read it with both lists aligned on i (what its text says it does: "identify the two
  values, adjacent or not, that have the largest gap between them"). Its loop over i runs from the
  end with a strict `>`, so on ties the largest i wins; so here (gaps within 1e-12 count as ties).
* `refine_interval`: the two *adjacent* distinct lambdas a round refines between: inside
  LARGEST-JUMP's pair, the adjacent interval with the largest rise (ties: the largest index);
  where naturalness rises nowhere (flat or falling), the wider interval (in log lambda, the upper
  on a tie) next to the most natural point (the largest lambda on a tie).
* `next_lambdas`: one round of Alg. 5: k lambdas evenly spaced in log space, over
  [lambda_min, lambda_max] in the first round and strictly inside `refine_interval` afterwards, so
  a later round never asks for a lambda the history has. Alg. 5 spaces them over the closed
  interval, which re-runs its two ends (`endpoints=True` gives that literal version).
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
    "LAMBDA_MIN", "LAMBDA_MAX", "LAMBDA_RTOL", "log_spaced", "distinct_history", "largest_jump",
    "refine_interval", "next_lambdas", "pareto_mask", "pareto_front", "frontier_auc", "adversarialness",
]

LAMBDA_MIN = 1e-5
LAMBDA_MAX = 10.0
"""The lambda range the thesis sweeps (§6.4)."""
LAMBDA_RTOL = 1e-9
"""Lambdas whose logs differ by at most this (a relative tolerance) are the same lambda."""
TIE = 1e-12
"""Naturalness differences within this are ties."""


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


def distinct_history(naturalness: Sequence[float], lambdas: Sequence[float],
                     rtol: float = LAMBDA_RTOL) -> tuple[np.ndarray, np.ndarray]:
    """A history as one point per distinct lambda, sorted by lambda.

    Lambdas whose logs differ by at most `rtol` (a relative tolerance) from the smallest of their
    group are one lambda: the group keeps that smallest lambda and the mean naturalness of its runs
    (a lambda re-run, or the same run listed by two rounds, is one point, not two).

    Returns:
        (lambdas, naturalness), each (m,), lambdas strictly increasing.
    """
    s = np.asarray(naturalness, float).ravel()
    lam = np.asarray(lambdas, float).ravel()
    if s.shape != lam.shape:
        raise ValueError(f"naturalness {s.shape} and lambdas {lam.shape} differ in size")
    if not (np.isfinite(lam).all() and (lam > 0).all()):
        raise ValueError("lambdas must be finite and > 0")
    if not np.isfinite(s).all():
        raise ValueError("naturalness must be finite")
    order = np.argsort(lam, kind="stable")
    s, lam = s[order], lam[order]
    x = np.log(lam)
    starts = [0] if lam.size else []
    for i in range(1, lam.size):
        if x[i] - x[starts[-1]] > rtol:
            starts.append(i)
    group = np.searchsorted(starts, np.arange(lam.size), side="right") - 1
    counts = np.maximum(np.bincount(group, minlength=len(starts)), 1)
    means = np.bincount(group, weights=s, minlength=len(starts)) / counts
    return lam[starts], means


def _jump(s: np.ndarray, window: int) -> tuple[int, int, float]:
    """LARGEST-JUMP on naturalness `s` sorted by (distinct) lambda: (lo index, hi index, its rise)."""
    n = s.size
    # window minima ending at i, maxima starting at i; np.argmin/argmax take the first index on ties
    pad_lo = np.concatenate([np.full(window - 1, np.inf), s])
    pad_hi = np.concatenate([s, np.full(window - 1, -np.inf)])
    win_lo = np.lib.stride_tricks.sliding_window_view(pad_lo, window)  # row i: s[i-L+1 .. i]
    win_hi = np.lib.stride_tricks.sliding_window_view(pad_hi, window)  # row i: s[i .. i+L-1]
    lo_idx = np.arange(n) - (window - 1) + win_lo.argmin(1)
    hi_idx = np.arange(n) + win_hi.argmax(1)
    gap = s[hi_idx] - s[lo_idx]
    # the largest i among the ties, as Alg. 6's loop from the end; gaps within TIE count as ties, so
    # that 0.8 - 0.1 and 0.9 - 0.2 tie as they do on paper
    i = int(np.flatnonzero(gap >= gap.max() - TIE)[-1])
    return int(lo_idx[i]), int(hi_idx[i]), float(gap[i])


def _distinct(naturalness, lambdas, window: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    if window < 2:
        raise ValueError(f"window must be >= 2, got {window}")
    lam, s = distinct_history(naturalness, lambdas)
    if lam.size < 2:
        raise ValueError(f"{what} needs runs at two or more distinct lambdas, got {lam.size} "
                         f"({len(np.ravel(lambdas))} runs); run a full first round")
    return lam, s


def largest_jump(naturalness: Sequence[float], lambdas: Sequence[float],
                 window: int = 2) -> tuple[float, float]:
    """LARGEST-JUMP (thesis Alg. 6): the two lambdas between which naturalness rises the most.

    Args:
        naturalness: (n,) naturalness of each run.
        lambdas: (n,) the lambda of each run (any order; repeated lambdas are one point with their
            mean naturalness, `distinct_history`); at least two distinct lambdas.
        window: the sliding window L (>= 2; L = 1 compares each value with itself).

    Returns:
        (lambda_lo, lambda_hi), lambda_lo <= lambda_hi, the lambdas of the lowest value in the
        window ending at the chosen position and of the highest in the window starting there; not
        necessarily adjacent (`refine_interval` gives the adjacent pair a round refines), and equal
        where naturalness rises nowhere and the last position wins.
    """
    lam, s = _distinct(naturalness, lambdas, window, "LARGEST-JUMP")
    a, b, _ = _jump(s, window)
    return float(lam[a]), float(lam[b])


def refine_interval(naturalness: Sequence[float], lambdas: Sequence[float], window: int = 2,
                    k: int = 1) -> tuple[float, float]:
    """The interval the next round of Alg. 5 refines: two *adjacent* distinct lambdas of the history.

    On the distinct history (`distinct_history`: repeated lambdas are one point, their mean
    naturalness), sorted by lambda:

    * LARGEST-JUMP (window L) names the pair (a, b) between which naturalness rises the most; of
      the adjacent intervals between a and b, the one with the largest rise s[m+1] - s[m] (that
      rise is positive: the rises from a to b sum to the jump). Ties, within 1e-12, at either step
      go to the largest index (Alg. 6's loop from the end).
    * Collapsed: naturalness rises nowhere (every LARGEST-JUMP gap within 1e-12 of 0: flat or
      falling with lambda). The most natural point (the largest lambda among ties) and, of the
      interval below and the interval above it, the one wider in log lambda (the upper on a tie).
    * An interval too narrow to hold `k` new lambdas distinct at `LAMBDA_RTOL` from each other and
      from its ends (log width <= (k + 1) * LAMBDA_RTOL) gives way to the widest interval of the
      history (in log lambda; the upper on a tie); a ValueError where every interval is that narrow.

    Returns:
        (lo, hi), lo < hi, two adjacent lambdas of the history: no run of the history lies strictly
        between them.
    """
    lam, s = _distinct(naturalness, lambdas, window, "LARGEST-JUMP")
    a, b, gap = _jump(s, window)
    if gap > TIE:
        rise = np.diff(s[a:b + 1])
        m = a + int(np.flatnonzero(rise >= rise.max() - TIE)[-1])
    else:
        top = int(np.flatnonzero(s >= s.max() - TIE)[-1])
        x = np.log(lam)
        below = x[top] - x[top - 1] if top > 0 else -np.inf
        above = x[top + 1] - x[top] if top + 1 < lam.size else -np.inf
        m = top if above >= below else top - 1
    widths = np.diff(np.log(lam))
    if widths[m] <= (k + 1) * LAMBDA_RTOL:
        m = int(np.flatnonzero(widths == widths.max())[-1])
        if widths[m] <= (k + 1) * LAMBDA_RTOL:
            raise ValueError(f"every interval of the history is too narrow for {k} new lambdas "
                             f"distinct at relative tolerance {LAMBDA_RTOL:g}")
    return float(lam[m]), float(lam[m + 1])


def next_lambdas(naturalness: Sequence[float], lambdas: Sequence[float], k: int = 6,
                 lam_min: float = LAMBDA_MIN, lam_max: float = LAMBDA_MAX, window: int = 2,
                 endpoints: bool = False) -> np.ndarray:
    """The k lambdas of the next round of Alg. 5 for one seed's history.

    The first round: k lambdas log-spaced over [lam_min, lam_max], both included. Later rounds: k
    lambdas log-spaced strictly inside `refine_interval` (two adjacent distinct lambdas of the
    history), so that none of them is a lambda of the history (at relative tolerance
    `LAMBDA_RTOL`) and none repeats another.

    Args:
        naturalness, lambdas: the history so far (empty for the first round; else at least two
            distinct lambdas, a ValueError otherwise).
        k: lambdas per round.
        lam_min, lam_max: the first round's range.
        window: LARGEST-JUMP's window.
        endpoints: in later rounds, space the k over the closed interval (literal Alg. 5): its two
            ends are lambdas of the history (a frontier reuses those runs), k - 2 are new.
    """
    if len(lambdas) == 0:
        return log_spaced(lam_min, lam_max, k, endpoints=True)
    lo, hi = refine_interval(naturalness, lambdas, window, k)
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
