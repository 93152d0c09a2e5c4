"""The checks a loader makes before it trusts what it reads, and a writer before it writes.

Names read from manifests stay inside the artifact (`inside`); arrays and weights have the
shapes their loader expects (`check_arrays`, `load_state`); a manifest has the types hrirobust
writes (`check_manifest`) and is hrirobust's at all (`is_ours`, `artifact_kind`,
`enclosing_artifact`); an out holds nothing a write would wrongly replace (`check_out`,
`replacing_other_kinds`). Each failed check is a one-line UsageError naming the file and saying
how to fix it. `core.artifacts` uses them and re-exports them.
"""

from __future__ import annotations

import contextlib
import contextvars
import json
import os
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from hrirobust.core.errors import UsageError

MANIFEST = "manifest.json"
"""The file that makes a directory an artifact."""


def inside(root: str | os.PathLike, name: str, what: str) -> Path:
    """`root / name`, refused (UsageError) unless it stays inside `root` after resolving `..`
    and symbolic links: names read from manifests and member names are data, not paths."""
    root = Path(root)
    if not isinstance(name, str) or not name or Path(name).is_absolute() or ".." in Path(name).parts:
        raise UsageError(f"{what}: the name {short_repr(name)} is not a relative path inside it; the artifact "
                         "was edited or damaged: re-create it")
    p = root / name
    real_root = os.path.realpath(root)
    real = os.path.realpath(p)
    if real != real_root and not real.startswith(real_root.rstrip(os.sep) + os.sep):
        raise UsageError(f"{what}: {name} leads outside the artifact (to {real}); re-create it")
    return p


def short_repr(value: Any, limit: int = 60) -> str:
    """`repr(value)`, cut to `limit` characters for error lines."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def check_arrays(arrays: Mapping[str, np.ndarray], shapes: Mapping[str, tuple[Any, ...]],
                 where: str | os.PathLike) -> None:
    """Check named arrays against shape patterns; a UsageError names the file and the array.

    Each pattern is a tuple with one entry per dimension: an int (that size), None (any size),
    or a name such as "N" (any size, the same wherever that name appears); a last entry `...`
    allows any further dimensions. So `{"obs": ("N", "T", ...), "lengths": ("N",)}` says both
    arrays hold the same episodes. An array missing from `arrays` is an error; extra arrays are
    allowed.
    """
    sizes: dict[str, tuple[str, int]] = {}
    for key, pattern in shapes.items():
        if key not in arrays:
            raise UsageError(f"{where} has no array '{key}' (it has {', '.join(sorted(arrays)) or 'none'}); "
                             "re-create the artifact")
        a = arrays[key]
        open_end = bool(pattern) and pattern[-1] is Ellipsis
        pattern = pattern[:-1] if open_end else pattern
        if a.ndim < len(pattern) or (a.ndim != len(pattern) and not open_end):
            raise UsageError(f"{where}: array '{key}' has shape {a.shape}, expected {len(pattern)}"
                             f"{' or more' if open_end else ''} dimension(s); re-create the artifact")
        if a.dtype.kind not in "biuf":
            raise UsageError(f"{where}: array '{key}' holds {a.dtype}, not numbers; re-create the artifact")
        for dim, (want, got) in enumerate(zip(pattern, a.shape)):
            if isinstance(want, int) and got != want:
                raise UsageError(f"{where}: array '{key}' has shape {a.shape}, expected size {want} in "
                                 f"dimension {dim}; re-create the artifact")
            if isinstance(want, str):
                first = sizes.setdefault(want, (key, got))
                if first[1] != got:
                    raise UsageError(f"{where}: array '{key}' has {got} in dimension {dim} but '{first[0]}' has "
                                     f"{first[1]}; one was cut short or edited: re-create the artifact")


def load_state(module: Any, state: Mapping[str, Any], where: str | os.PathLike) -> None:
    """`module.load_state_dict(state)`, with missing, unexpected or mis-shaped weights a
    one-line UsageError naming `where` and the first such tensor."""
    own = module.state_dict()
    missing = [k for k in own if k not in state]
    extra = [k for k in state if k not in own]
    if missing or extra:
        what = f"lacks '{missing[0]}'" if missing else f"has an unexpected '{extra[0]}'"
        raise UsageError(f"{where} {what}: the weights do not fit this model; re-create the artifact")
    for k, v in own.items():
        got = tuple(getattr(state[k], "shape", ()))
        if got != tuple(v.shape):
            raise UsageError(f"{where}: weight '{k}' has shape {got}, the model expects {tuple(v.shape)}; "
                             "re-create the artifact")
    module.load_state_dict(dict(state))


_MANIFEST_TYPES: dict[str, tuple[type, ...]] = {
    "kind": (str,), "schema": (int,), "hrirobust_version": (str,), "created": (str,), "config": (dict,),
    "inputs": (dict,), "files": (list,), "meta": (dict,), "metrics": (dict,),
}


def check_manifest(manifest: dict, where: str | os.PathLike) -> None:
    """A UsageError naming the first key of a (hand-edited) manifest whose value has the wrong type."""
    for key, types in _MANIFEST_TYPES.items():
        if key in manifest and (not isinstance(manifest[key], types) or isinstance(manifest[key], bool)):
            want = " or ".join(t.__name__ for t in types)
            raise UsageError(f"{where}: '{key}' is {manifest[key]!r}, not a {want}; the manifest was edited "
                             "or damaged: re-create the artifact")
    if not all(isinstance(f, str) for f in manifest.get("files", [])):
        raise UsageError(f"{where}: 'files' must list file names; re-create the artifact")


def is_ours(manifest: Any) -> bool:
    """Whether a parsed `manifest.json` is an hrirobust manifest: a mapping with a string
    'kind', an integer 'schema' and the 'hrirobust_version' that wrote it. Browser extensions,
    web apps and other tools also write files of that name."""
    return (isinstance(manifest, dict) and isinstance(manifest.get("kind"), str)
            and isinstance(manifest.get("schema"), int) and not isinstance(manifest.get("schema"), bool)
            and isinstance(manifest.get("hrirobust_version"), str))


MANIFEST_LIMIT = 16 << 20
"""A manifest larger than this is not one hrirobust wrote."""


def artifact_kind(path: str | os.PathLike) -> str | None:
    """The kind of the hrirobust artifact at `path`, or None when `path` is not one (no
    manifest, an unreadable one, or another program's `manifest.json`)."""
    m = Path(path) / MANIFEST
    try:
        if not m.is_file() or m.stat().st_size > MANIFEST_LIMIT:
            return None
        manifest = json.loads(m.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return None
    return manifest["kind"] if is_ours(manifest) else None


def is_artifact(path: str | os.PathLike) -> bool:
    """Whether `path` is a directory holding an hrirobust manifest (see `is_ours`)."""
    return artifact_kind(path) is not None


def enclosing_artifact(path: str | os.PathLike) -> Path | None:
    """The nearest strict ancestor of `path` that is an hrirobust artifact, if any."""
    p = Path(os.path.abspath(path)).parent
    while True:
        if is_artifact(p):
            return p
        if p.parent == p:
            return None
        p = p.parent


_REPLACE_KINDS: contextvars.ContextVar[bool] = contextvars.ContextVar("replace_kinds", default=False)


@contextlib.contextmanager
def replacing_other_kinds() -> Iterator[None]:
    """Let `write_artifact` replace an artifact of another kind (the CLI's `--force`)."""
    token = _REPLACE_KINDS.set(True)
    try:
        yield
    finally:
        _REPLACE_KINDS.reset(token)


def check_out(out: Path, kind: str | Iterable[str] | None = None, flag: str = "--out") -> None:
    """Refuse to write an artifact over what is not ours: an existing file, a symbolic link, a
    non-empty directory that is not an hrirobust artifact, or (unless `replacing_other_kinds`)
    an artifact of a kind other than `kind`."""
    if out.is_symlink():
        raise UsageError(f"{flag} {out} is a symbolic link; give the path of a directory to write")
    if out.exists() and not out.is_dir():
        raise UsageError(f"{flag} {out} is an existing file; give a directory path")
    if not out.is_dir():
        return
    existing = artifact_kind(out)
    if existing is None and any(out.iterdir()):
        raise UsageError(
            f"{flag} {out} is a non-empty directory that is not an artifact; refusing to "
            "replace it: choose another path or remove it"
        )
    kinds = [kind] if isinstance(kind, str) else list(kind) if kind is not None else None
    if existing is not None and kinds is not None and existing not in kinds and not _REPLACE_KINDS.get():
        raise UsageError(
            f"{flag} {out} is a '{existing}' artifact, and this writes a '{'/'.join(kinds)}' one; choose "
            "another path, or give --force to replace it"
        )
