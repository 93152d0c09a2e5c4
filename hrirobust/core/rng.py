"""Explicit random generators: library code takes a generator, never seeds globally."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import numpy as np


def make_rng(seed: int | None) -> np.random.Generator:
    """A numpy generator for `seed` (fresh entropy when None)."""
    return np.random.default_rng(seed)


def spawn_seeds(seed: int, n: int) -> list[int]:
    """`n` independent child seeds derived from `seed` (for seeds of parallel runs)."""
    ss = np.random.SeedSequence(seed)
    return [int(s.generate_state(1)[0]) for s in ss.spawn(n)]


@contextlib.contextmanager
def torch_seed(seed: int) -> Iterator[None]:
    """Seed torch's global generator inside the block only (for layer initialisation).

    The previous global state is restored afterwards, so nothing leaks out of the block.
    """
    import torch

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        yield
