"""Environments: gymnasium envs registered as `hrirobust/NAME-vN`, with named feature vectors.

Importing `hrirobust.envs` registers every env with gymnasium, as gymnasium plugin packages do,
so `gymnasium.make("hrirobust/...")` works after `import hrirobust.envs`.
Each env module (or subpackage) in this package that defines `REGISTRATIONS`, a list of
keyword dicts for `gymnasium.register` (id, entry_point, max_episode_steps, kwargs...), is
discovered by `register_envs()`, so adding an env touches no other file. Entry points are
strings, so registering imports no simulator: where `REGISTRATIONS` is written with literals
and the module's own constants (`dict(id=ENV_ID, ...)`), it is read from the module's source
without importing the module (the Reacher and LunarLander modules import MuJoCo and Box2D);
otherwise the module is imported.

Every env's unwrapped instance declares `feature_names`, `feature_tags` (see `features`) and
`reward_terms`, the names of its reward's terms; each step's `info` holds `info["features"]` and
`info["reward_terms"]` ({name: value}, summing to the step's reward). tests/test_contracts_envs.py
checks this, gymnasium's `check_env`, seeding and observation spaces for every registered id.
"""

from __future__ import annotations

import ast
import importlib
import os
import pkgutil
from pathlib import Path

# MuJoCo picks its GL backend when it is first imported, and hrirobust renders offscreen only
# (videos, `render`): EGL unless the user chose (MUJOCO_GL=osmesa is the software fallback).
os.environ.setdefault("MUJOCO_GL", "egl")

_done = False
_SKIP = ("features", "physics")
"""Modules that register nothing."""


def register_envs() -> list[str]:
    """Register every hrirobust env with gymnasium (idempotent); returns their ids."""
    global _done
    import gymnasium as gym

    ids: list[str] = []
    for info in pkgutil.iter_modules(__path__):
        if info.name.startswith("_") or info.name in _SKIP:
            continue
        for reg in _registrations(info.name, info.ispkg):
            ids.append(reg["id"])
            if not _done and reg["id"] not in gym.registry:
                gym.register(**reg)
    _done = True
    return sorted(ids)


def _registrations(name: str, ispkg: bool) -> list[dict]:
    """The `REGISTRATIONS` of submodule `name`: read from its source where it is literal, else
    from the imported module."""
    src = Path(__path__[0]) / name / "__init__.py" if ispkg else Path(__path__[0]) / f"{name}.py"
    found = _literal_registrations(src.read_text()) if src.is_file() else None
    if found is not None:
        return found
    return list(getattr(importlib.import_module(f"{__name__}.{name}"), "REGISTRATIONS", []))


def _literal_registrations(source: str) -> list[dict] | None:
    """Module-level `REGISTRATIONS` evaluated from literals, `dict(...)` calls and the names of
    earlier literal module constants; [] if the module has none, None if it is not literal."""
    consts: dict[str, object] = {}
    for node in ast.parse(source).body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1:
            target, value = node.targets[0], node.value
        elif isinstance(node, ast.AnnAssign) and node.value is not None:
            target, value = node.target, node.value
        else:
            continue
        if not isinstance(target, ast.Name):
            continue
        try:
            literal = ast.literal_eval(_Inline(consts).visit(value))
        except (ValueError, TypeError, SyntaxError):
            if target.id == "REGISTRATIONS":
                return None
            consts.pop(target.id, None)
            continue
        if target.id == "REGISTRATIONS":
            return list(literal)
        consts[target.id] = literal
    return []


class _Inline(ast.NodeTransformer):
    """Rewrites `dict(k=v, ...)` as a dict display and known constant names as their values."""

    def __init__(self, consts: dict[str, object]):
        self.consts = consts

    def visit_Name(self, node: ast.Name):
        return ast.Constant(self.consts[node.id]) if node.id in self.consts else node

    def visit_Call(self, node: ast.Call):
        self.generic_visit(node)
        if (isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args
                and all(k.arg is not None for k in node.keywords)):
            return ast.Dict(keys=[ast.Constant(k.arg) for k in node.keywords], values=[k.value for k in node.keywords])
        return node


def make(env_id: str, **kwargs):
    """`gymnasium.make` for any env, with hrirobust's registered and a clear error otherwise."""
    import gymnasium as gym

    from hrirobust.core.errors import UsageError

    ids = register_envs()
    try:
        return gym.make(env_id, **kwargs)
    except gym.error.Error as e:
        raise UsageError(f"--env {env_id!r}: {e}; hrirobust envs: {', '.join(ids)}") from e


register_envs()
