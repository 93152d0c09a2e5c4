import dataclasses
from typing import Literal, Optional

import pytest

from hrirobust.core.config import parse_sets, resolve_config
from hrirobust.core.errors import UsageError


@dataclasses.dataclass(frozen=True)
class Cfg:
    lr: float = 1e-3
    """Learning rate."""
    steps: int = 10
    hidden: tuple[int, ...] = (64, 64)
    name: str = "x"
    mode: Literal["joint", "independent"] = "joint"
    fast: bool = False
    limit: Optional[int] = None


def test_precedence(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("lr: 0.1\nsteps: 5\nname: yaml\n")
    cfg = resolve_config(Cfg, f, ["steps=7", "hidden=[8, 8]"], name="flag", fast=None)
    assert cfg == Cfg(lr=0.1, steps=7, hidden=(8, 8), name="flag")
    assert dataclasses.is_dataclass(cfg)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.lr = 2.0


def test_types_coerced():
    cfg = resolve_config(Cfg, None, ["hidden=16,32", "fast=true", "limit=3", "lr=1e-2", "mode=independent"])
    assert cfg.hidden == (16, 32) and cfg.fast is True and cfg.limit == 3 and cfg.lr == 0.01
    assert resolve_config(Cfg, None, ["limit=null"]).limit is None


@pytest.mark.parametrize("sets, match", [
    (["stesp=3"], "unknown config key 'stesp'"),
    (["steps=abc"], "config key 'steps': expected an integer"),
    (["steps=1.5"], "config key 'steps': expected an integer"),
    (["fast=maybe"], "config key 'fast': expected true or false"),
    (["mode=both"], "config key 'mode'"),
    (["lr"], "not of the form key=value"),
])
def test_bad_sets(sets, match):
    with pytest.raises(UsageError, match=match):
        resolve_config(Cfg, None, sets)


def test_bad_yaml_file(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("lr: [1, 2\nsteps: 3\n")
    with pytest.raises(UsageError, match="invalid YAML"):
        resolve_config(Cfg, f)
    f.write_text("- 1\n- 2\n")
    with pytest.raises(UsageError, match="must be a mapping"):
        resolve_config(Cfg, f)
    f.write_text("typo_key: 1\n")
    with pytest.raises(UsageError, match=r"unknown config key 'typo_key' \(from --config"):
        resolve_config(Cfg, f)
    with pytest.raises(UsageError, match="does not exist"):
        resolve_config(Cfg, tmp_path / "nope.yaml")


def test_parse_sets_yaml_scalars():
    assert parse_sets(["a=1", "b=0.5", "c=true", "d=hello", "e=[1,2]", "f="]) == {
        "a": 1, "b": 0.5, "c": True, "d": "hello", "e": [1, 2], "f": ""}
