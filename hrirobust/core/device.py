"""Torch device selection with errors that say what is available, and CPU thread counts."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from hrirobust.core.errors import UsageError


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run torch on `n` CPU threads inside the block (0: leave torch's setting), restoring the
    process-wide count after it.

    Acting with a small MLP on a batch of a few observations is fastest on one thread (extra
    threads wait on each other), while minibatch updates may gain from more."""
    import torch

    before = torch.get_num_threads()
    if n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def resolve_device(name: str | None = "auto"):
    """`torch.device` for "cpu", "cuda", "cuda:N", "mps" or "auto" (cuda when available)."""
    import torch

    name = (name or "auto").lower()
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(name)
    except RuntimeError as e:
        raise UsageError(f"--device {name!r} is not a torch device; use cpu, cuda, cuda:N or auto") from e
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise UsageError(f"--device {name}: CUDA is not available here; use --device cpu")
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise UsageError(f"--device {name}: only {torch.cuda.device_count()} CUDA device(s) here")
    if dev.type == "mps" and not torch.backends.mps.is_available():
        raise UsageError(f"--device {name}: MPS is not available here; use --device cpu")
    return dev
