"""Benchmarks behind `hrirobust bench NAME`, each against its peer or baseline in the same run.

A benchmark is a module in this package that defines:

    NAME = "reward-fit"            # the name on the command line
    DESCRIPTION = "one line"       # shown in `hrirobust bench --help`
    def run(quick: bool = False) -> dict: ...   # flat results; printed, and as JSON with --json

Modules are discovered, so adding a benchmark touches no other file.
"""

from __future__ import annotations

import importlib
import pkgutil
from types import ModuleType


def discover() -> dict[str, ModuleType]:
    """Benchmark modules by their NAME."""
    out: dict[str, ModuleType] = {}
    for info in pkgutil.iter_modules(__path__):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(mod, "NAME") and hasattr(mod, "run"):
            out[mod.NAME] = mod
    return dict(sorted(out.items()))
