"""Environment distributions M_devel and M_deploy (thesis §4.3): grids of initial placements.

The grids of the authors' code (rdb-cl `rdb/envs/drive2d/worlds/week6.py`, `Week6_03_v1`, the
world with "much more sparse (common-case) events ... dense interactions are rare events"):
car 0 starts in the middle lane (x = 0) and car 1 in the goal lane (x = -w), each at a
longitudinal offset y in [-2, 2) in steps of 0.25; cone 0 at x in {-0.16, -0.06} and cone 1
at x in {0, 0.1}, each at y in [-2, 2) in steps of 0.1. Most roads are therefore nearly empty
around the ego car and dense scenes are rare, the long tail that makes proposals matter.

Starts are filtered as rdb-cl's "distance" naturalness does (`_get_natural_tasks`): a car is
too close when it is laterally within a car width of the ego car and between a car length
behind and two ahead; a cone is too close when it is laterally within a car width *or*
longitudinally in that band (rdb-cl's `logical_or`, which also removes cones in the ego lane).
This leaves 274,400 valid environments of M_devel, the thesis' "274k".

M_deploy draws the cars from a tighter range around the ego car (y in [-1.25, 1.25)), which
shifts the difficulty metric towards a long tail (thesis §4.3). rdb-cl does not contain its
M_deploy; this range gives 98,000 environments (the thesis: 91k).

A distribution is enumerable (index i of the grid, mixed radix over the eight coordinates) and
sampleable (uniform over the valid grid points, by rejection).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import torch

from hrirobust.envs.driving import core


def _arange(lo: float, hi: float, step: float) -> tuple[float, ...]:
    """numpy's arange(lo, hi, step) (hi excluded), rounded so the grid points are exact."""
    n = int(np.ceil((hi - lo) / step - 1e-9))
    return tuple(round(lo + i * step, 6) for i in range(n))


@dataclasses.dataclass(frozen=True)
class EnvDistribution:
    """A grid of environments: one axis of values per coordinate (car 0 x, y, car 1 x, y,
    cone 0 x, y, cone 1 x, y)."""

    name: str
    axes: tuple[tuple[float, ...], ...]

    def __post_init__(self):
        if len(self.axes) != core.ENV_DIM:
            raise ValueError(f"an environment grid needs {core.ENV_DIM} axes, got {len(self.axes)}")

    @property
    def grid_size(self) -> int:
        """Number of grid points before colliding starts are filtered."""
        return int(np.prod([len(a) for a in self.axes]))

    def from_index(self, idx: np.ndarray) -> torch.Tensor:
        """(n, 8) environments at grid indices `idx` (n,) (mixed radix, last axis fastest)."""
        idx = np.asarray(idx, dtype=np.int64)
        cols = []
        for axis in reversed(self.axes):
            cols.append(np.asarray(axis)[idx % len(axis)])
            idx = idx // len(axis)
        return torch.tensor(np.stack(cols[::-1], axis=1), dtype=torch.float32)

    def valid(self, env: torch.Tensor) -> torch.Tensor:
        """(n,) True where no car or cone starts too close to the ego car (rdb-cl's filter)."""
        pts = env.reshape(-1, 4, 2)
        dx, dy = pts[..., 0], pts[..., 1]  # offsets from the ego car at the origin
        near_x = dx.abs() < core.CAR_WIDTH
        # cars: car - ego in (-length, 2 length); cones: ego - cone in that band
        car_band = (dy[:, :2] > -core.CAR_LENGTH) & (dy[:, :2] < 2 * core.CAR_LENGTH)
        cone_band = (-dy[:, 2:] > -core.CAR_LENGTH) & (-dy[:, 2:] < 2 * core.CAR_LENGTH)
        cars_close = (near_x[:, :2] & car_band).any(1)
        cones_close = (near_x[:, 2:] | cone_band).any(1)
        return ~(cars_close | cones_close)

    def sample(self, n: int, rng: np.random.Generator) -> torch.Tensor:
        """(n, 8) environments drawn uniformly from the valid grid points."""
        out: list[torch.Tensor] = []
        have = 0
        while have < n:
            env = self.from_index(rng.integers(0, self.grid_size, size=max(8 * (n - have), 64)))
            env = env[self.valid(env)]
            out.append(env)
            have += env.shape[0]
        return torch.cat(out)[:n]

    def enumerate(self, chunk: int = 1 << 20) -> torch.Tensor:
        """(n_valid, 8) every valid environment of the grid."""
        return _enumerate(self, chunk)

    def count(self) -> int:
        """Number of valid environments."""
        return int(self.enumerate().shape[0])

    def hardest(self, n: int) -> torch.Tensor:
        """(n, 8) the n valid environments of highest difficulty (`core.difficulty`)."""
        return _hardest(self, n)


@functools.lru_cache(maxsize=4)
def _enumerate(dist: EnvDistribution, chunk: int) -> torch.Tensor:
    parts = []
    for start in range(0, dist.grid_size, chunk):
        env = dist.from_index(np.arange(start, min(start + chunk, dist.grid_size)))
        parts.append(env[dist.valid(env)])
    return torch.cat(parts)


@functools.lru_cache(maxsize=4)
def _hardest(dist: EnvDistribution, n: int) -> torch.Tensor:
    env = dist.enumerate()
    order = torch.argsort(core.difficulty(env), descending=True, stable=True)
    return env[order[:n]]


W = core.LANE_WIDTH
_CONE_Y = _arange(-2.0, 2.0, 0.1)
M_DEVEL = EnvDistribution("devel", (
    (0.0,), _arange(-2.0, 2.0, 0.25), (-W,), _arange(-2.0, 2.0, 0.25),
    _arange(-0.16, 0.0, 0.1), _CONE_Y, _arange(0.0, 0.16, 0.1), _CONE_Y))
M_DEPLOY = EnvDistribution("deploy", (
    (0.0,), _arange(-1.25, 1.25, 0.25), (-W,), _arange(-1.25, 1.25, 0.25),
    _arange(-0.16, 0.0, 0.1), _CONE_Y, _arange(0.0, 0.16, 0.1), _CONE_Y))
DISTRIBUTIONS = {"devel": M_DEVEL, "deploy": M_DEPLOY}
