"""Stepping a batch of `MjData` of one model, optionally on several threads.

MuJoCo's Python bindings release the GIL inside `mj_step`, so N independent `MjData` can be
stepped by a few threads at once: the batch is cut into equal contiguous chunks, the calling
thread steps the first and a persistent pool the others. Each `MjData` is stepped exactly as it
would be alone (same calls, same order within an env), so results are bit-identical for any
thread count; only the Python work between the C calls is serialised.

The thread count comes from the `threads` argument, else the `HRIROBUST_PHYSICS_THREADS`
environment variable, else 1: training processes are often fanned out one per core (population
members, recipe `--jobs`), where more threads would only oversubscribe the machine.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from hrirobust.core.errors import UsageError

ENV_VAR = "HRIROBUST_PHYSICS_THREADS"


def cpu_cores() -> int:
    """The CPU cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def physics_threads(threads: int | None, num_envs: int) -> int:
    """The thread count to use for `num_envs` envs (argument, else $HRIROBUST_PHYSICS_THREADS, else 1)."""
    if threads is None:
        raw = os.environ.get(ENV_VAR, "1")
        try:
            threads = int(raw)
        except ValueError:
            raise UsageError(f"{ENV_VAR}={raw!r}: give a whole number of threads (1 = no threads)") from None
    if threads < 1:
        raise UsageError(f"physics threads must be at least 1, got {threads} (1 = no threads)")
    return max(1, min(int(threads), int(num_envs)))


class BatchStepper:
    """`step(ctrl, nstep)`: write row i of `ctrl` into `datas[i].ctrl` and run `nstep` MuJoCo
    steps, for every i, on `threads` threads."""

    def __init__(self, model: mujoco.MjModel, datas: list[mujoco.MjData], threads: int | None = None):
        self.model = model
        self.threads = physics_threads(threads, len(datas))
        bounds = np.linspace(0, len(datas), self.threads + 1).round().astype(int)
        self._chunks = [(int(a), [d.ctrl for d in datas[a:b]], datas[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]
        self._pool = ThreadPoolExecutor(self.threads - 1, thread_name_prefix="mjstep") if self.threads > 1 else None

    def _run(self, chunk, ctrl: np.ndarray, nstep: int) -> None:
        start, ctrls, datas = chunk
        m, step = self.model, mujoco.mj_step
        for k, (c, d) in enumerate(zip(ctrls, datas)):
            c[:] = ctrl[start + k]
            step(m, d, nstep=nstep)

    def step(self, ctrl: np.ndarray, nstep: int) -> None:
        if self._pool is None:
            self._run(self._chunks[0], ctrl, nstep)
            return
        futures = [self._pool.submit(self._run, c, ctrl, nstep) for c in self._chunks[1:]]
        self._run(self._chunks[0], ctrl, nstep)
        for f in futures:
            f.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
