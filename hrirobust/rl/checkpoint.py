"""Resumable PPO and SAC checkpoints (kinds "ppo-checkpoint" and "sac-checkpoint", schema 1), as
safetensors and JSON (no pickle).

A checkpoint holds each agent's policy and Adam state, the torch generator, the reward scalers
and the training history, and the config it was written with: a run resumes only from a
checkpoint of the same config, less the keys in `NOT_IN_KEY`. Adam's state is stored per parameter
index; a checkpoint from before the policy's actor and critic became two `nn.Sequential`s (its
state indexed by the stacked parameters) is converted on load. A SAC checkpoint (`save_sac_checkpoint`) holds the policy (actor, critics,
observation statistics), the target critics, the temperature, the three Adam states, the replay
buffer's filled rows, the episode statistics' windows and the generator.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from hrirobust.core.artifacts import load_artifact, load_state, write_artifact
from hrirobust.core.errors import UsageError
from hrirobust.rl.policies import (
    Policy,
    from_stacked_layout,
    stacked_names,
    stacked_parameter_names,
)

KIND = "ppo-checkpoint"
SAC_KIND = "sac-checkpoint"
KINDS = (KIND, SAC_KIND)
SCHEMA = 1
NOT_IN_KEY = ("checkpoint_every", "update_threads", "fast_update")
"""Config keys a resumed run may change: how often it saves, its threads, which update path it takes
(both paths compute the same update)."""


def is_checkpoint(path: str | os.PathLike) -> bool:
    """Whether `path` is a checkpoint this module wrote: a directory whose manifest says kind
    "ppo-checkpoint" or "sac-checkpoint" (the marker; only such a directory is ever removed)."""
    p = Path(path)
    if p.is_symlink() or not p.is_dir():
        return False
    try:
        manifest = json.loads((p / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return False
    return isinstance(manifest, dict) and manifest.get("kind") in KINDS


def check_checkpoint_path(path: str | os.PathLike) -> None:
    """A UsageError when `path` exists and is not a checkpoint (a user's file or folder): it is
    never resumed from, written over or removed."""
    p = Path(path)
    if (p.exists() or p.is_symlink()) and not is_checkpoint(p):
        raise UsageError(f"{p} exists and is not an hrirobust checkpoint (no ppo- or sac-checkpoint manifest); "
                         "move it away: the checkpoint of this --out is written there")


def remove_checkpoint(path: str | os.PathLike) -> bool:
    """Remove the checkpoint at `path` if it carries the marker; returns whether it did."""
    if not is_checkpoint(path):
        return False
    shutil.rmtree(path)
    return True


def _strip(d: Any) -> Any:
    """A JSON config less the keys a resumed run may change, in every section."""
    if isinstance(d, dict):
        return {k: _strip(v) for k, v in d.items() if k not in NOT_IN_KEY}
    return d


def _with_defaults(saved: Any, default: Any) -> Any:
    """`saved` with the keys it lacks taken from `default`, in every section (a key added to the
    config after a checkpoint was written matches it at its default)."""
    if not (isinstance(saved, dict) and isinstance(default, dict)):
        return saved
    return {**default, **{k: _with_defaults(v, default.get(k)) for k, v in saved.items()}}


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def config_key(cfg) -> dict:
    """The config as JSON would store it, less the keys a resumed run may change."""
    return _strip(json.loads(json.dumps(dataclasses.asdict(cfg))))


def save_checkpoint(path: str | os.PathLike, cfg, iteration: int, history: list, pols: Mapping,
                    opts: Mapping[str, torch.optim.Optimizer], scalers: Mapping, gen: torch.Generator) -> None:
    """Write the state after `iteration` iterations at `path` (atomically, replacing an older one)."""
    with write_artifact(path, KIND, SCHEMA, config=cfg) as w:
        for n, p in pols.items():
            w.save_tensors(p.state_dict(), f"policy-{n}.safetensors")
        for n, o in opts.items():
            _save_optimizer(w, n, o)
        w.save_tensors({"torch_rng": gen.get_state()}, "rng.safetensors")
        w.save_json({"iteration": iteration, "scalers": {n: s.state_dict() for n, s in scalers.items()},
                     "history": history}, "state.json")
        w.meta["iteration"] = iteration


def load_checkpoint(path: str | os.PathLike, cfg, pols: Mapping, opts: Mapping[str, torch.optim.Optimizer],
                    scalers: Mapping, gen: torch.Generator) -> tuple[int, list]:
    """Restore policies, optimisers, reward scalers and generator in place; returns (iteration,
    history). A checkpoint written with another config is a UsageError naming the keys that differ."""
    art = load_artifact(path, KIND, SCHEMA, what="checkpoint")
    _check_config(art, cfg, path)
    for n, p in pols.items():
        load_state(p, art.load_tensors(f"policy-{n}.safetensors"), art.path / f"policy-{n}.safetensors")
    for n, o in opts.items():
        steps = art.load_json(f"optim-{n}-steps.json")
        if steps:
            where = art.path / f"optim-{n}.safetensors"
            t = art.load_tensors(f"optim-{n}.safetensors")
            params = [q for g in o.param_groups for q in g["params"]]
            with art.reading(f"optim-{n}-steps.json"):
                state = {int(i): {"step": torch.tensor(float(s)), "exp_avg": t[f"{i}.exp_avg"],
                                  "exp_avg_sq": t[f"{i}.exp_avg_sq"]} for i, s in steps.items()}
            if not _fits(state, params):
                state = _from_stacked_state(pols[n], state) or state
            for i, st in state.items():  # Adam would only fail at its next step
                shape = tuple(params[i].shape) if 0 <= i < len(params) else None
                for key in ("exp_avg", "exp_avg_sq"):
                    if shape is None or tuple(st[key].shape) != shape:
                        raise UsageError(f"{where}: '{i}.{key}' has shape {tuple(st[key].shape)}, the parameter "
                                         f"{shape}; the checkpoint is damaged: remove it (or --fresh)")
            sd = o.state_dict()
            sd["state"] = state
            o.load_state_dict(sd)
    rng = art.load_tensors("rng.safetensors")
    with art.reading("rng.safetensors"):
        gen.set_state(rng["torch_rng"])
    state = art.load_json("state.json")
    with art.reading("state.json"):
        for n, s in scalers.items():
            s.load_state_dict(state["scalers"][n])
        return int(state["iteration"]), list(state["history"])


def _check_config(art, cfg, path) -> None:
    """A UsageError naming the keys that differ when checkpoint `art` was written with another config."""
    saved, now = _strip(art.config), config_key(cfg)
    saved = _with_defaults(saved, config_key(type(cfg)()))
    if saved != now:
        flat_saved, flat_now = _flat(saved), _flat(now)
        diff = sorted(k for k in set(flat_saved) | set(flat_now) if flat_saved.get(k) != flat_now.get(k))
        raise UsageError(f"checkpoint {path} was written with a different config ({', '.join(diff)} differ); "
                         "remove it to start afresh or rerun with the same config")


def _save_optimizer(w, name: str, o: torch.optim.Optimizer) -> None:
    """Adam's moments (`optim-NAME.safetensors`) and step counts (`optim-NAME-steps.json`) per parameter index."""
    tensors, steps = {}, {}
    for i, st in o.state_dict()["state"].items():
        tensors[f"{i}.exp_avg"], tensors[f"{i}.exp_avg_sq"] = st["exp_avg"], st["exp_avg_sq"]
        steps[str(i)] = float(st["step"])
    if tensors:
        w.save_tensors(tensors, f"optim-{name}.safetensors")
    w.save_json(steps, f"optim-{name}-steps.json")


def _load_optimizer(art, name: str, o: torch.optim.Optimizer) -> None:
    """Restore what `_save_optimizer` wrote into `o` (shapes checked against its parameters)."""
    steps = art.load_json(f"optim-{name}-steps.json")
    if not steps:
        return
    t = art.load_tensors(f"optim-{name}.safetensors")
    params = [q for g in o.param_groups for q in g["params"]]
    with art.reading(f"optim-{name}-steps.json"):
        state = {int(i): {"step": torch.tensor(float(s)), "exp_avg": t[f"{i}.exp_avg"],
                          "exp_avg_sq": t[f"{i}.exp_avg_sq"]} for i, s in steps.items()}
    fits = all(0 <= i < len(params) and tuple(st[k].shape) == tuple(params[i].shape)
               for i, st in state.items() for k in ("exp_avg", "exp_avg_sq"))
    if not fits:
        raise UsageError(f"{art.path / f'optim-{name}.safetensors'}: the moments do not fit the parameters; "
                         "the checkpoint is damaged: remove it (or --fresh)")
    sd = o.state_dict()
    sd["state"] = state
    o.load_state_dict(sd)


def save_sac_checkpoint(path: str | os.PathLike, cfg, iteration: int, history: list, pol, st, buf, stats,
                        gen: torch.Generator) -> None:
    """Write SAC's state after `iteration` iterations at `path` (atomically, replacing an older one):
    `pol` a `SACPolicy`, `st` its `sac.SACState`, `buf` the `ReplayBuffer`, `stats` the `EpisodeStats`."""
    with write_artifact(path, SAC_KIND, SCHEMA, config=cfg) as w:
        w.save_tensors(pol.state_dict(), "policy-agent.safetensors")
        w.save_tensors({f"target.{i}": t for i, t in enumerate(st.target)} | {"log_alpha": st.log_alpha.detach()},
                       "sac.safetensors")
        for n, o in st.opts.items():
            _save_optimizer(w, n, o)
        w.save_tensors(buf.state_dict(), "replay.safetensors")
        w.save_tensors({"torch_rng": gen.get_state()}, "rng.safetensors")
        w.save_json({"iteration": iteration, "updates": st.updates, "history": history,
                     "episodes": {k: [float(x) for x in v] for k, v in stats.recent.items()}}, "state.json")
        w.meta["iteration"] = iteration


def load_sac_checkpoint(path: str | os.PathLike, cfg, pol, st, buf, stats, gen: torch.Generator) -> tuple[int, list]:
    """Restore what `save_sac_checkpoint` wrote, in place; returns (iteration, history). A checkpoint
    written with another config is a UsageError naming the keys that differ."""
    art = load_artifact(path, SAC_KIND, SCHEMA, what="checkpoint")
    _check_config(art, cfg, path)
    load_state(pol, art.load_tensors("policy-agent.safetensors"), art.path / "policy-agent.safetensors")
    t = art.load_tensors("sac.safetensors")
    with art.reading("sac.safetensors"), torch.no_grad():
        for i, target in enumerate(st.target):
            target.copy_(t[f"target.{i}"])
        st.log_alpha.copy_(t["log_alpha"])
    for n, o in st.opts.items():
        _load_optimizer(art, n, o)
    replay = art.load_tensors("replay.safetensors")
    with art.reading("replay.safetensors"):
        buf.load_state_dict(replay)
    rng = art.load_tensors("rng.safetensors")
    with art.reading("rng.safetensors"):
        gen.set_state(rng["torch_rng"])
    state = art.load_json("state.json")
    with art.reading("state.json"):
        st.updates = int(state["updates"])
        for k, v in state["episodes"].items():
            stats.recent[k].clear()
            stats.recent[k].extend(v)
        return int(state["iteration"]), list(state["history"])


def _fits(state: Mapping[int, Mapping], params: list) -> bool:
    return all(0 <= i < len(params) and tuple(st["exp_avg"].shape) == tuple(params[i].shape) for i, st in state.items())


def _from_stacked_state(policy, state: Mapping[int, Mapping]) -> dict | None:
    """Adam's `state` of a checkpoint written while `policy`'s actor and critic layers were stacked
    parameters (before issue 28), indexed by that layout's parameters: indexed by today's, each
    stacked moment split as the weights are (`policies.from_stacked_layout`). None where `policy`
    is not a `Policy` or `state` has more entries than that layout had parameters."""
    if not isinstance(policy, Policy):
        return None
    old = stacked_parameter_names(policy)
    if any(not 0 <= i < len(old) for i in state):
        return None
    by_name = {old[i]: st for i, st in state.items()}
    moments = {key: from_stacked_layout(policy, {k: st[key] for k, st in by_name.items()})
               for key in ("exp_avg", "exp_avg_sq")}
    was = {new: o for o, pair in stacked_names(policy).items() for new in pair}
    index = {name: j for j, (name, _) in enumerate(policy.named_parameters())}
    out = {}
    for name, m in moments["exp_avg"].items():
        if name not in index or was.get(name, name) not in by_name:
            return None
        out[index[name]] = {"step": by_name[was.get(name, name)]["step"], "exp_avg": m.contiguous(),
                            "exp_avg_sq": moments["exp_avg_sq"][name].contiguous()}
    return out
