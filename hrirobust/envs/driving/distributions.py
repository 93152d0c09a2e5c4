"""Environment distributions M_devel and M_deploy (thesis §4.3): grids of initial placements.

Each car starts on a lane centre at a longitudinal offset from a grid; each cone anywhere on a
lateral grid across the road at an offset ahead. M_deploy draws the cars from a tighter range
of offsets around the ego car, which shifts the difficulty metric towards a long tail. Starts
where a car or cone overlaps the ego car (or the two cars overlap) are filtered out.

A distribution is enumerable (index i of the grid, mixed radix over the eight coordinates) and
sampleable (uniform over the valid grid points, by rejection).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from hrirobust.envs.driving import core


def _grid(lo: float, hi: float, step: float) -> tuple[float, ...]:
    n = int(round((hi - lo) / step)) + 1
    return tuple(round(lo + i * step, 6) for i in range(n))


@dataclasses.dataclass(frozen=True)
class EnvDistribution:
    """A grid of environments (car 0, car 1, cone 0, cone 1 placements)."""

    name: str
    car_x: tuple[float, ...]
    car_y: tuple[float, ...]
    cone_x: tuple[float, ...]
    cone_y: tuple[float, ...]
    min_car_gap: float = 0.15
    """A car this close to the ego car's start (or to the other car) is a colliding start."""
    min_cone_gap: float = 0.1

    @property
    def axes(self) -> tuple[tuple[float, ...], ...]:
        return (self.car_x, self.car_y, self.car_x, self.car_y,
                self.cone_x, self.cone_y, self.cone_x, self.cone_y)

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
        """(n,) True where no car or cone starts on the ego car and the cars do not overlap."""
        pts = env.reshape(-1, 4, 2)
        d = pts.norm(dim=-1)
        cars_apart = (pts[:, 0] - pts[:, 1]).norm(dim=-1) >= self.min_car_gap
        return (d[:, :2] >= self.min_car_gap).all(1) & (d[:, 2:] >= self.min_cone_gap).all(1) & cars_apart

    def sample(self, n: int, rng: np.random.Generator) -> torch.Tensor:
        """(n, 8) environments drawn uniformly from the valid grid points."""
        out: list[torch.Tensor] = []
        have = 0
        while have < n:
            env = self.from_index(rng.integers(0, self.grid_size, size=max(2 * (n - have), 16)))
            env = env[self.valid(env)]
            out.append(env)
            have += env.shape[0]
        return torch.cat(out)[:n]

    def enumerate(self, chunk: int = 1 << 20) -> torch.Tensor:
        """(n_valid, 8) every valid environment of the grid."""
        parts = []
        for start in range(0, self.grid_size, chunk):
            env = self.from_index(np.arange(start, min(start + chunk, self.grid_size)))
            parts.append(env[self.valid(env)])
        return torch.cat(parts)

    def count(self) -> int:
        """Number of valid environments."""
        return int(self.enumerate().shape[0])


W = core.LANE_WIDTH
M_DEVEL = EnvDistribution(
    name="devel", car_x=core.LANES, car_y=_grid(-0.5, 1.25, 0.25),
    cone_x=core.LANES, cone_y=_grid(0.25, 1.5, 0.25),
)
M_DEPLOY = EnvDistribution(
    name="deploy", car_x=core.LANES, car_y=_grid(-0.25, 0.5, 0.125),
    cone_x=core.LANES, cone_y=_grid(0.25, 1.5, 0.25),
)
DISTRIBUTIONS = {"devel": M_DEVEL, "deploy": M_DEPLOY}
