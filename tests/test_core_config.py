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


@dataclasses.dataclass(frozen=True)
class Inner:
    lr: float = 1e-3
    """Section learning rate."""
    hidden: tuple[int, ...] = (8,)

    def __post_init__(self):
        from hrirobust.core.config import check_positive

        check_positive(self, "lr", "hidden")


@dataclasses.dataclass(frozen=True)
class Outer:
    steps: int = 3
    kl: Inner = Inner()


def test_nested_sections(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("kl:\n  lr: 0.5\n  hidden: [4, 4]\n")
    cfg = resolve_config(Outer, f, ["kl.lr=0.25"], presets={"steps": 9, "kl": {"hidden": [2]}})
    assert cfg == Outer(steps=9, kl=Inner(lr=0.25, hidden=(4, 4)))
    assert resolve_config(Outer, None, [], **{"kl.lr": 2.0}).kl == Inner(lr=2.0)
    assert resolve_config(Outer).kl == Inner()


@pytest.mark.parametrize("sets, match", [
    (["kl.lrr=1"], "unknown config key 'kl.lrr'"),
    (["kl=3"], "config key 'kl' is a section"),
    (["steps.x=1"], "'steps' has no sub-keys"),
    (["kl.lr=abc"], "config key 'kl.lr': expected a number"),
    (["kl.lr=-1"], "config key 'lr' = -1.0 must be positive"),
    (["kl.lr=nan"], "config key 'kl.lr': 'nan' is not a finite number"),
    (["kl.lr=.inf"], "config key 'kl.lr': inf is not a finite number"),
])
def test_nested_bad_sets(sets, match):
    with pytest.raises(UsageError, match=match):
        resolve_config(Outer, None, sets)


@dataclasses.dataclass(frozen=True)
class WithDefaultSection:
    kl: Inner = dataclasses.field(default_factory=lambda: Inner(lr=0.5, hidden=(3,)))


def test_section_keeps_parent_defaults():
    from hrirobust.core.config import config_from_dict

    cfg = resolve_config(WithDefaultSection, None, ["kl.hidden=[7]"])
    assert cfg.kl == Inner(lr=0.5, hidden=(7,))
    assert config_from_dict(WithDefaultSection, dataclasses.asdict(cfg)) == cfg
    with pytest.raises(UsageError, match="unknown config key 'kl.x'"):
        config_from_dict(WithDefaultSection, {"kl": {"x": 1}})


def test_presets_have_one_form_and_one_lookup():
    """Every named preset is a partial override looked up by `core.config.preset`: a deep copy,
    None for None, an unknown name one line with the choices; reward-weight presets override the
    task's defaults as the adversary's and the teachers' override theirs."""
    from hrirobust.core.config import preset
    from hrirobust.core.errors import UsageError
    from hrirobust.envs.assistive.core import resolve_weights
    from hrirobust.envs.assistive.itch import PRESETS, WEIGHTS
    from hrirobust.rigid.adversary import PRESETS as ADV

    reg = {"a": {"x": [1]}}
    got = preset(reg, "a", "--preset")
    got["x"].append(2)
    assert reg["a"]["x"] == [1] and preset(reg, None, "--preset") is None
    with pytest.raises(UsageError, match=r"--preset 'b' is not one of a$"):
        preset(reg, "b", "--preset")
    assert resolve_weights("rigid", WEIGHTS, PRESETS) == {**WEIGHTS, "distance": 2.0, "contact_nonarm": 0.05}
    assert resolve_weights("default", WEIGHTS, PRESETS) == WEIGHTS
    with pytest.raises(UsageError, match="reward_weights 'nope' is not one of default, rigid; or give a mapping"):
        resolve_weights("nope", WEIGHTS, PRESETS)
    for registry in (PRESETS, ADV):  # partial overrides, not whole settings
        assert all(isinstance(v, dict) for v in registry.values()) and {} in registry.values()
