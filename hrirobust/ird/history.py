"""The design history file: the environments designed so far and the proxy weights given.

```yaml
mode: joint              # joint: each proxy works on every environment so far;
                         # independent: each proxy works on its own environment only
designs:
  - env: {car0: [0.0, 0.5], car1: [-0.13, 1.0], cone0: [0.13, 0.75], cone1: [-0.13, 1.25]}
    weights: {speed: 2.5, control: 2.0, lane: 1.25, car: 1.0, obstacle: 1.1, fence: 2.7}
```

Weights name driving features (speed, control, lane, car, obstacle, fence); a design that
weighs a feature no earlier design did adds that feature from then on (thesis §4.2).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import torch
import yaml

from hrirobust.core.config import read_yaml
from hrirobust.core.errors import UsageError
from hrirobust.envs.driving import core

ENV_KEYS = ("car0", "car1", "cone0", "cone1")


@dataclasses.dataclass(frozen=True)
class Design:
    env: torch.Tensor
    """(8,) the environment."""
    weights: dict[str, float]
    """Proxy weights by feature name."""


@dataclasses.dataclass(frozen=True)
class History:
    mode: str = "joint"
    designs: tuple[Design, ...] = ()

    @property
    def envs(self) -> torch.Tensor:
        """(n, 8) the designed environments."""
        if not self.designs:
            return torch.zeros(0, core.ENV_DIM)
        return torch.stack([d.env for d in self.designs])

    def with_design(self, design: Design) -> History:
        return dataclasses.replace(self, designs=self.designs + (design,))


def env_to_dict(env: torch.Tensor) -> dict[str, list[float]]:
    v = [round(float(x), 6) for x in env.tolist()]
    return {k: v[2 * i:2 * i + 2] for i, k in enumerate(ENV_KEYS)}


def env_from_dict(d, where: str) -> torch.Tensor:
    if not isinstance(d, dict):
        raise UsageError(f"{where}: 'env' must be a mapping with {', '.join(ENV_KEYS)}; got {d!r}")
    missing = [k for k in ENV_KEYS if k not in d]
    extra = [k for k in d if k not in ENV_KEYS]
    if missing or extra:
        raise UsageError(f"{where}: 'env' needs exactly the keys {', '.join(ENV_KEYS)}"
                         f"{'; missing ' + ', '.join(missing) if missing else ''}"
                         f"{'; unknown ' + ', '.join(map(str, extra)) if extra else ''}")
    vals = []
    for k in ENV_KEYS:
        p = d[k]
        if not (isinstance(p, (list, tuple)) and len(p) == 2
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in p)):
            raise UsageError(f"{where}: env.{k} must be [x, y] finite numbers, got {p!r}")
        vals.extend(float(x) for x in p)
    return torch.tensor(vals, dtype=torch.float32)


def weights_from_dict(d, where: str) -> dict[str, float]:
    if not isinstance(d, dict) or not d:
        raise UsageError(f"{where}: 'weights' must be a mapping of feature names to numbers "
                         f"({', '.join(core.FEATURES)}); got {d!r}")
    out = {}
    for k, v in d.items():
        if k not in core.FEATURES:
            raise UsageError(f"{where}: unknown feature {k!r} in weights; features: {', '.join(core.FEATURES)}")
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
            raise UsageError(f"{where}: weights.{k} must be a positive finite number, got {v!r}")
        out[k] = float(v)
    return out


def parse_history(data, source: str) -> History:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise UsageError(f"{source}: must be a mapping with 'mode' and 'designs'")
    unknown = [k for k in data if k not in ("mode", "designs")]
    if unknown:
        raise UsageError(f"{source}: unknown key(s) {', '.join(map(str, unknown))}; expected mode, designs")
    mode = data.get("mode", "joint")
    if mode not in ("joint", "independent"):
        raise UsageError(f"{source}: mode {mode!r} must be joint or independent")
    raw = data.get("designs") or []
    if not isinstance(raw, list):
        raise UsageError(f"{source}: 'designs' must be a list of entries with env and weights")
    designs = []
    for i, entry in enumerate(raw):
        where = f"{source}: designs[{i}]"
        if not isinstance(entry, dict) or "env" not in entry or "weights" not in entry:
            raise UsageError(f"{where} must have 'env' and 'weights'; got {entry!r}")
        extra = [k for k in entry if k not in ("env", "weights")]
        if extra:
            raise UsageError(f"{where}: unknown key(s) {', '.join(map(str, extra))}; expected env, weights")
        designs.append(Design(env_from_dict(entry["env"], where), weights_from_dict(entry["weights"], where)))
    return History(mode, tuple(designs))


def load_history(path: str | Path, what: str = "--history") -> History:
    p = Path(path)
    data = read_yaml(p, what, "write a YAML file with 'mode' and 'designs' (an empty list starts a new design)")
    return parse_history(data, f"{what} {p}")


def history_to_dict(h: History) -> dict:
    return {"mode": h.mode, "designs": [
        {"env": env_to_dict(d.env), "weights": {k: float(f"{v:.7g}") for k, v in d.weights.items()}}
        for d in h.designs]}


def history_to_yaml(h: History) -> str:
    return yaml.safe_dump(history_to_dict(h), sort_keys=False, default_flow_style=None)


def write_history(path: str | Path, h: History) -> Path:
    """Write `h` as a history YAML file at `path`, atomically."""
    from hrirobust.core.artifacts import atomic_file

    with atomic_file(path) as f:
        f.write(history_to_yaml(h))
    return Path(path)
