"""Checks every verb gets before it does any work: its values and its outputs.

`main.build_app` wraps each verb's callback with `guard`, which, from the parsed flags alone:

- refuses text input files (YAML, JSON, JSONL, CSV) that are not UTF-8;
- refuses seeds outside [0, 2**32), negative integers, zero for counts and sizes (`POSITIVE`)
  and floats that are NaN or infinite;
- checks each output (`--out`, `--markdown`, `--video`): a directory output may not be an
  existing file or a non-empty directory that is not an artifact (unless it is a run the verb
  resumes, `RUN_FOLDERS`), a file output may not be a
  directory, its directory must be writable, and no output may be (or contain) an input or
  another output (`IN_PLACE` lists the documented exceptions);
- holds the writer lock (`core.locks`) of every output for the verb's whole run, so a second
  writer of the same path exits 2 naming the first one's pid before it computes anything.

Inputs and outputs named in `--config` or `--set` (a key whose value names an existing path; an
`out`, `markdown` or `video` key) are checked as if they were flags. An output may not lie
inside any hrirobust artifact (it would change the artifact), nor replace an artifact of
another kind than the verb writes (`OUT_KINDS`) unless `--force` is given; files a verb writes
beside its output (`SIDE_OUTPUTS`) follow the same rules. Counts are bounded (`core.config.
COUNT_LIMITS`), output names must fit the file system, and the output's directory must really
accept a file (a probe write, since `os.access` says yes for root on `/proc`).

A new verb is covered by default: the rules go by parameter names and types.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import math
import os
import tempfile
from pathlib import Path
from typing import Annotated, Any

import typer

from hrirobust.core.config import SEED_LIMIT, check_bounds, parse_sets, read_yaml_config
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
OUT_KINDS: dict[str, tuple[str, ...]] = {
    "policy-train": ("policy",), "policy-rollout": ("trajectories",), "prefs-generate": ("preferences",),
    "reward-fit": ("reward",), "reward-eval": ("reward-eval",), "ird-propose": ("ird-proposal",),
    "ird-experiment": ("ird-experiment",), "ird-serve": ("ird-proposal",), "human-cooptimize": ("human-population",),
    "pair-rollout": ("pair-trajectories",), "palm-train": ("palm-model",), "palm-adapt": ("palm-model",),
    "rigid-adversary": ("policy",), "rigid-frontier": ("rigid-frontier",), "rigid-personalize": ("policy",),
    "rigid-robustify": ("policy",), "rigid-naturalness": ("rigid-naturalness",),
    "cos-infer": ("cos-lambda-posterior",), "cos-mcq": ("cos-mcq",),
}
"""The artifact kind each verb writes at its directory `--out` (checked by the CLI contract)."""


def _is_iterate_run(out: Path) -> bool:
    from hrirobust.reward.iterate import is_run

    return is_run(out)


RUN_FOLDERS = {"reward-iterate": _is_iterate_run}
"""Verbs whose directory `--out` is a folder of artifacts they resume (not an artifact itself):
a non-empty `--out` is let through when it holds such a run; the verb then checks the run."""
SIDE_OUTPUTS = {"rigid-compare": lambda out: [out.with_suffix(".png")]}
SEED_TEMPLATES = ("palm-train",)
"""Verbs with a `--seeds` list whose `--out` holds `{seed}`: one artifact per seed, each output
checked and locked as a flag of its own (`seed_outputs`)."""
"""Files a verb writes beside its `--out`, from the out path."""
FILE_SUFFIXES: dict[str, dict[str, tuple[str, ...]]] = {
    "policy-eval": {"out": (".json", ".csv")}, "policy-rollout": {"video": (".mp4", ".gif")},
    "ird-render": {"out": (".png", ".pdf", ".svg")}, "render": {"out": (".mp4", ".gif")},
    "palm-eval": {"out": (".json", ".csv")}, "palm-table": {"out": (".md", ".json")}, "palm-plot": {"out": (".png",)},
    "rigid-compare": {"out": (".md",)},
}
"""The suffixes a file output may have, per verb and output, where the format follows the suffix
(outputs of one format, such as a JSONL or Markdown file, take any name)."""
NAME_LIMIT = 200
"""The longest file name an output may have: the file system's 255 less the `.tmp-NAME-XXXXXXXX`
and `.NAME.lock` siblings written beside it."""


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
            check_bounds(name, x, flag)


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
            try:  # a value that is not a file name at all (a long --set text) is not a text input
                is_text = p.suffix.lower() in TEXT_SUFFIXES and p.is_file() and p.stat().st_size <= TEXT_LIMIT
            except (OSError, ValueError):
                is_text = False
            if is_text:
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


def _flatten(data: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted key, value) of every leaf of a nested config mapping."""
    if not isinstance(data, dict):
        return [(prefix, data)]
    out: list[tuple[str, Any]] = []
    for k, v in data.items():
        out += _flatten(v, f"{prefix}{k}.") if isinstance(v, dict) else [(f"{prefix}{k}", v)]
    return out


VARS_NOT_CONFIG = {"recipe run", "recipe show"}
"""Verbs whose `--set` pairs are recipe vars (text pasted into commands), not config keys."""


def config_values(values: dict[str, Any]) -> list[tuple[str, str, Any]]:
    """(label, dotted key, value) of every key the verb's `--config` file and `--set` pairs give
    (later ones win, as in `resolve_config`). A file that cannot be read is skipped here: the
    verb reports it in its own words."""
    layers: list[tuple[str, dict]] = []
    if values.get("config") is not None:
        with contextlib.suppress(UsageError):
            layers.append(("--config", read_yaml_config(values["config"])))
    if values.get("sets"):
        with contextlib.suppress(UsageError):
            layers.append(("--set", parse_sets(values["sets"])))
    merged: dict[str, tuple[str, Any]] = {}
    for label, data in layers:
        for key, v in _flatten(data):
            merged[key.replace("-", "_")] = (label, v)
    return [(label, key, v) for key, (label, v) in merged.items()]


def _path_values(v: Any) -> list[str]:
    return [str(x) for x in (v if isinstance(v, (list, tuple)) else (v,))
            if isinstance(x, (str, os.PathLike)) and not isinstance(x, bool) and str(x)]


def _input_paths(params: dict[str, Any], values: dict[str, Any], skip: set[str] = frozenset()
                 ) -> list[tuple[str, str]]:
    """(flag, realpath) of every non-output value, flag or config key, that names an existing
    path (`skip`: names documented as replaced in place)."""
    given: list[tuple[str, Any]] = []
    for name, v in values.items():
        if name not in OUTPUTS and name in params and v is not None and name not in skip:
            given.append((_flag(params[name]), v))
    for label, key, v in config_values(values):
        if key not in OUTPUTS and key.rsplit(".", 1)[-1] not in skip:
            given.append((f"{label} {key}", v))
    found = []
    for flag, v in given:
        for x in _path_values(v):
            text = x if os.path.exists(x) else x.rsplit("#", 1)[0]  # POPULATION#member: a member of it
            if text and os.path.exists(text):
                found.append((flag, os.path.realpath(text)))
    return found


def _output_values(params: dict[str, Any], values: dict[str, Any]) -> list[tuple[str, str, Path]]:
    """(name, flag, path) of every output: a flag, else an output key of `--config` / `--set`."""
    outs = [(name, _flag(params[name]), values[name]) for name in OUTPUTS
            if values.get(name) is not None and name in params]
    given = {name for name, _, _ in outs}
    for label, key, v in config_values(values):
        if key in OUTPUTS and key not in given and isinstance(v, (str, os.PathLike)) and not isinstance(v, bool):
            outs.append((key, f"{label} {key}", v))
    for _, flag, v in outs:
        if not str(v):
            raise UsageError(f"{flag} is empty; give a path")
    return [(name, flag, Path(v)) for name, flag, v in outs]


def parse_seeds(text: str | None, flag: str = "--seeds") -> list[int] | None:
    """A comma-separated list of distinct seeds ("0,1,2"), each checked by `check_seed`; None for None."""
    if text is None:
        return None
    try:
        seeds = [int(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"{flag} {text!r}: give seeds as integers joined by commas, e.g. 0,1,2") from None
    if not seeds:
        raise UsageError(f"{flag} is empty: give seeds as integers joined by commas, e.g. 0,1,2")
    if len(set(seeds)) != len(seeds):
        raise UsageError(f"{flag} {text}: a seed is given twice; give each once")
    for x in seeds:
        check_seed(x, flag)
    return seeds


def seed_outputs(out: Path, seeds: list[int] | None, flag: str = "--out") -> list[Path]:
    """The outputs of `out` for `seeds` (`SEED_TEMPLATES`): with `{seed}` in `out` one per seed,
    else `out` itself for at most one seed."""
    if "{seed}" not in str(out):
        if seeds is not None and len(seeds) > 1:
            raise UsageError(f"{flag} {out}: with {len(seeds)} seeds give a path holding {{seed}} "
                             f"(e.g. {out}-s{{seed}}), filled in with each seed")
        return [out]
    if seeds is None:
        raise UsageError(f"{flag} {out} holds {{seed}}: give the seeds with --seeds (e.g. --seeds 0,1,2)")
    return [Path(str(out).replace("{seed}", str(x))) for x in seeds]


def _accepts_files(directory: Path) -> bool:
    """Whether a file can really be created in `directory` (a probe, removed at once)."""
    if not _writable(directory):
        return False
    try:
        fd, probe = tempfile.mkstemp(prefix=".hrirobust-probe-", dir=directory)
    except OSError:
        return False
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)
    return True


def _check_output(flag: str, out: Path, is_dir: bool, kinds: tuple[str, ...] | None = None,
                  resumes: bool = False) -> None:
    from hrirobust.core.artifacts import check_out, enclosing_artifact

    if out.is_symlink() and not out.exists():
        raise UsageError(f"{flag} {out} is a dangling symbolic link; remove it or give another path")
    if is_dir:
        if not resumes:
            check_out(out, kinds, flag)
    elif out.is_dir():
        raise UsageError(f"{flag} {out} is a directory; give a file path")
    holder = enclosing_artifact(out)
    if holder is not None:
        raise UsageError(f"{flag} {out} lies inside the artifact {holder}; writing there would change it: "
                         "choose a path outside it")
    ancestor = Path(os.path.abspath(out)).parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise UsageError(f"{flag} {out}: {ancestor} is a file, so nothing can be written below it")
    if not _accepts_files(ancestor):
        raise UsageError(f"{flag} {out}: the directory {ancestor} is not writable; choose another path")


def _check_name(flag: str, out: Path) -> None:
    """File names must leave room for the temporary and lock siblings; paths must fit PATH_MAX."""
    for part in Path(os.path.abspath(out)).parts:
        if len(os.fsencode(part)) > NAME_LIMIT:
            raise UsageError(f"{flag}: the name {part[:24]}... has {len(os.fsencode(part))} bytes; "
                             f"give names of at most {NAME_LIMIT}")
    if len(os.fsencode(os.path.abspath(out))) > 4000:
        raise UsageError(f"{flag}: the path has {len(os.fsencode(os.path.abspath(out)))} bytes; give a shorter one")


def _check_suffix(verb: str, name: str, flag: str, out: Path) -> None:
    allowed = FILE_SUFFIXES.get(verb, {}).get(name)
    if allowed and out.suffix.lower() not in allowed:
        raise UsageError(f"{flag} {out}: give a file name ending in {' or '.join(allowed)}")


def check_outputs(verb: str, params: dict[str, Any], values: dict[str, Any]) -> list[tuple[str, Path]]:
    """Check the outputs in `values` (see the module docstring); returns (flag, path) of each,
    side outputs included."""
    if verb in VARS_NOT_CONFIG:
        values = {k: v for k, v in values.items() if k not in ("sets", "config")}
    outs = _output_values(params, values)
    if verb in SEED_TEMPLATES:
        seeds = parse_seeds(values.get("seeds"))
        outs = [(name, flag, path) for name, flag, out in outs
                for path in (seed_outputs(out, seeds, flag) if name == "out" else [out])]
    for _, flag, out in list(outs):
        for side in SIDE_OUTPUTS.get(verb, lambda o: [])(out):
            outs.append(("side", f"{flag} (its {side.suffix} beside it)", side))
    inputs = _input_paths(params, values, IN_PLACE.get(verb, set()))
    seen: dict[str, str] = {}
    checked = []
    for _, flag, out in outs:
        _check_name(flag, out)
    for name, flag, out in outs:
        real = os.path.realpath(out)
        if real in seen:
            raise UsageError(f"{flag} {out} is also {seen[real]}; give each output its own path")
        seen[real] = flag
        for in_flag, in_real in inputs:
            if _inside(in_real, real) or _inside(real, in_real):
                what = "is" if in_real == real else "contains" if _inside(in_real, real) else "lies inside"
                raise UsageError(f"{flag} {out} {what} the input {in_flag} {in_real}; writing it would "
                                 "destroy the input: choose another output path")
        is_dir = name in params and _is_dir_output(params[name])
        if not is_dir and name != "side":
            _check_suffix(verb, name, flag, out)
        resumes = name == "out" and is_dir and verb in RUN_FOLDERS and not out.is_symlink() and RUN_FOLDERS[verb](out)
        _check_output(flag, out, is_dir, OUT_KINDS.get(verb) if name == "out" else None, resumes)
        checked.append((flag, out))
    return checked


FORCE_HELP = "Replace an existing artifact of another kind at --out (never a folder that is not an artifact)."


@functools.cache
def _force_prototype():
    app = typer.Typer()

    @app.command()
    def _f(force: Annotated[bool, typer.Option("--force", help=FORCE_HELP)] = False) -> None: ...

    return next(p for p in typer.main.get_command(app).params if p.name == "force")


def _force_option():
    """A typer-made `--force` flag, added to every verb that writes an artifact (`OUT_KINDS`);
    made once per process (a typer app is built for it) and copied for each verb."""
    return copy.copy(_force_prototype())


def guard(verb: str, command) -> None:
    """Wrap `command.callback` with the value and output checks and the writer locks."""
    callback = command.callback
    if callback is None or getattr(callback, "_hrirobust_guarded", False):
        return
    params = {p.name: p for p in command.params if p.expose_value}

    adds_force = verb in OUT_KINDS and "force" not in params
    if adds_force:
        command.params.append(_force_option())

    @functools.wraps(callback)
    def guarded(*args: Any, **kwargs: Any) -> Any:
        from hrirobust.core.artifacts import replacing_other_kinds

        force = kwargs.pop("force", False) if adds_force else False
        _check_values(params, kwargs)
        check_text_inputs(params, kwargs)
        with contextlib.ExitStack() as stack:
            if force:
                stack.enter_context(replacing_other_kinds())
            outs = check_outputs(verb, params, kwargs)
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
