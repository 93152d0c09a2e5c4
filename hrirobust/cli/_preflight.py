"""Checks every verb gets before it does any work: its values and its outputs.

`main.build_app` wraps each verb's callback with `guard`, which, from the parsed flags alone:

- refuses text input files (YAML, JSON, JSONL, CSV) that are not UTF-8;
- refuses seeds outside [0, 2**32), negative integers, zero for counts and sizes (`POSITIVE`)
  and floats that are NaN or infinite;
- checks each output (`--out`, `--markdown`, `--video`): a directory output may not be an
  existing file or a non-empty directory that is not an artifact, a file output may not be a
  directory, its directory must be writable, and no output may be (or contain) an input or
  another output (`IN_PLACE` lists the documented exceptions);
- holds the writer lock (`core.locks`) of every output for the verb's whole run, so a second
  writer of the same path exits 2 naming the first one's pid before it computes anything.

A new verb is covered by default: the rules go by parameter names and types.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
from pathlib import Path
from typing import Any

from hrirobust.core.config import SEED_LIMIT
from hrirobust.core.errors import UsageError
from hrirobust.core.locks import writer_lock

OUTPUTS = ("out", "markdown", "video")
"""Parameters that name files the verb writes."""
POSITIVE = {"steps", "num_envs", "episodes", "max_steps", "patience", "max_epochs",
            "particles", "candidates", "rounds", "seeds", "deploy", "jobs", "width", "height",
            "max_new_tokens", "batch_rows"}
"""Integer parameters for which 0 is meaningless (counts and sizes); every integer is >= 0."""
IN_PLACE = {"policy-train": {"init"}}
"""Inputs a verb documents it may replace in place (`policy-train --init P --out P` continues a run)."""
DIR_OUTPUTS_BY_HELP = ("artifact",)
"""An output whose help mentions one of these words is a directory (an artifact)."""


def _flag(param) -> str:
    return next((o for o in param.opts if o.startswith("--")), param.name)


def check_seed(value: int, what: str = "--seed") -> None:
    """Seeds are integers in [0, 2**32) everywhere, flags and config keys alike (`core.config`)."""
    if not 0 <= value < SEED_LIMIT:
        raise UsageError(f"{what} {value}: a seed is an integer from 0 to 2**32-1")


def _check_values(params: dict[str, Any], values: dict[str, Any]) -> None:
    for name, v in values.items():
        p = params.get(name)
        if p is None or v is None:
            continue
        flag = _flag(p)
        for x in (v if isinstance(v, (list, tuple)) else (v,)):
            if isinstance(x, bool):
                continue
            if isinstance(x, float) and not math.isfinite(x):
                raise UsageError(f"{flag} {x}: give a finite number")
            if isinstance(x, int):
                if name == "seed":
                    check_seed(x, flag)
                elif x < 0:
                    raise UsageError(f"{flag} {x}: must be at least 0")
                elif x == 0 and name in POSITIVE:
                    raise UsageError(f"{flag} 0: must be at least 1")


TEXT_SUFFIXES = (".yaml", ".yml", ".json", ".jsonl", ".csv", ".txt", ".md")
"""Input files read as text: they must be UTF-8 (checked up front, so the error is one line)."""
TEXT_LIMIT = 64 << 20
"""Text inputs larger than this are left to the verb's own reader."""


def check_text_inputs(params: dict[str, Any], values: dict[str, Any]) -> None:
    """A UsageError for the first text input file (by suffix) that is not UTF-8."""
    for name, v in values.items():
        if name in OUTPUTS or name not in params or v is None:
            continue
        for x in (v if isinstance(v, (list, tuple)) else (v,)):
            if not isinstance(x, (str, os.PathLike)) or isinstance(x, bool):
                continue
            p = Path(str(x))
            if p.suffix.lower() in TEXT_SUFFIXES and p.is_file() and p.stat().st_size <= TEXT_LIMIT:
                try:
                    p.read_bytes().decode("utf-8")
                except UnicodeDecodeError as e:
                    raise UsageError(f"{_flag(params[name])} {p} is not UTF-8 text (byte {e.start}); "
                                     "save it as UTF-8") from None


def _writable(path: Path) -> bool:
    return os.access(path, os.W_OK | os.X_OK)


def _is_dir_output(param) -> bool:
    text = (getattr(param, "help", "") or "").lower()
    return any(w in text for w in DIR_OUTPUTS_BY_HELP)


def _inside(child: str, parent: str) -> bool:
    return child == parent or child.startswith(parent.rstrip(os.sep) + os.sep)


def _input_paths(params: dict[str, Any], values: dict[str, Any]) -> list[tuple[str, str]]:
    """(flag, realpath) of every non-output value that names an existing path."""
    found = []
    for name, v in values.items():
        if name in OUTPUTS or name not in params or v is None:
            continue
        for x in (v if isinstance(v, (list, tuple)) else (v,)):
            if isinstance(x, (str, os.PathLike)) and not isinstance(x, bool) and str(x):
                text = str(x).split("#", 1)[0]  # POPULATION#member names a member of a directory
                if text and os.path.exists(text):
                    found.append((_flag(params[name]), os.path.realpath(text)))
    return found


def _check_output(flag: str, out: Path, is_dir: bool) -> None:
    from hrirobust.core.artifacts import is_artifact

    if is_dir:
        if out.exists() and not out.is_dir():
            raise UsageError(f"{flag} {out} is an existing file; give a directory path")
        if out.is_dir() and any(out.iterdir()) and not is_artifact(out):
            raise UsageError(f"{flag} {out} is a non-empty directory that is not an artifact; refusing to "
                             "replace it: choose another path or remove it")
    elif out.is_dir():
        raise UsageError(f"{flag} {out} is a directory; give a file path")
    ancestor = Path(os.path.abspath(out)).parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise UsageError(f"{flag} {out}: {ancestor} is a file, so nothing can be written below it")
    if not _writable(ancestor):
        raise UsageError(f"{flag} {out}: the directory {ancestor} is not writable; choose another path")


def check_outputs(verb: str, params: dict[str, Any], values: dict[str, Any]) -> list[tuple[str, Path]]:
    """Check the outputs in `values` (see the module docstring); returns (flag, path) of each."""
    outs = [(name, Path(values[name])) for name in OUTPUTS if values.get(name) is not None and name in params]
    inputs = [(f, p) for f, p in _input_paths(params, values)
              if f.lstrip("-").replace("-", "_") not in IN_PLACE.get(verb, set())]
    seen: dict[str, str] = {}
    for name, out in outs:
        flag = _flag(params[name])
        if not str(values[name]):
            raise UsageError(f"{flag} is empty; give a path")
        real = os.path.realpath(out)
        if real in seen:
            raise UsageError(f"{flag} {out} is also {seen[real]}; give each output its own path")
        seen[real] = flag
        for in_flag, in_real in inputs:
            if _inside(in_real, real):
                what = "is" if in_real == real else "contains"
                raise UsageError(f"{flag} {out} {what} the input {in_flag} {in_real}; writing it would "
                                 "destroy the input: choose another output path")
        _check_output(flag, out, _is_dir_output(params[name]))
    return [(_flag(params[name]), out) for name, out in outs]


def guard(verb: str, command) -> None:
    """Wrap `command.callback` with the value and output checks and the writer locks."""
    callback = command.callback
    if callback is None or getattr(callback, "_hrirobust_guarded", False):
        return
    params = {p.name: p for p in command.params if p.expose_value}

    @functools.wraps(callback)
    def guarded(*args: Any, **kwargs: Any) -> Any:
        _check_values(params, kwargs)
        check_text_inputs(params, kwargs)
        outs = check_outputs(verb, params, kwargs)
        with contextlib.ExitStack() as stack:
            for flag, out in outs:
                stack.enter_context(writer_lock(out, flag))
            return callback(*args, **kwargs)

    guarded._hrirobust_guarded = True  # type: ignore[attr-defined]
    command.callback = guarded


def guard_all(command, path: tuple[str, ...] = ()) -> None:
    """`guard` every leaf command under a click group."""
    if hasattr(command, "commands"):
        for name, sub in command.commands.items():
            guard_all(sub, path + (name,))
    else:
        guard(" ".join(path), command)
