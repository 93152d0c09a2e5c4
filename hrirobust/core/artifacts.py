"""File artifacts: a directory with `manifest.json` plus data files, written atomically.

An artifact is what every verb reads and writes. The manifest records the kind, the schema
version, the hrirobust version, the resolved config, the sha256 of each input artifact's
manifest and the creation time, so an artifact describes itself and its provenance.

Writes go to a temporary sibling directory; the manifest is written last and the directory is
renamed into place only when complete, so a killed writer never leaves a directory that loads,
and an existing artifact is replaced only by a complete new one. A writer holds the out's writer
lock (`core.locks`) while it writes, and first removes what killed writes of the same out left
beside it (`clean_stale`).

Nothing here unpickles: tensors are safetensors or `.npz` loaded with `allow_pickle=False`.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import datetime as _dt
import hashlib
import io
import json
import os
import re
import shutil
import tempfile
import uuid
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from hrirobust import __version__
from hrirobust.core.errors import UsageError
from hrirobust.core.locks import writer_lock

MANIFEST = "manifest.json"
_TMP_PREFIX = ".tmp-"
_OLD_PREFIX = ".old-"


def _jsonable(value: Any) -> Any:
    """Turn configs (dataclasses, tuples, paths, numpy scalars) into JSON values."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def sha256_file(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclasses.dataclass(frozen=True)
class Artifact:
    """A loaded artifact: its directory and its parsed manifest."""

    path: Path
    manifest: dict

    @property
    def kind(self) -> str:
        return self.manifest["kind"]

    @property
    def config(self) -> dict:
        return self.manifest.get("config", {})

    @property
    def meta(self) -> dict:
        """Free-form metadata the writer stored (spaces, feature names, ...)."""
        return self.manifest.get("meta", {})

    @property
    def metrics(self) -> dict:
        return self.manifest.get("metrics", {})

    def file(self, name: str) -> Path:
        """Path of a data file, with a clear error when it is missing."""
        p = self.path / name
        if not p.exists():
            raise UsageError(
                f"artifact {self.path} ({self.kind}) is missing its file '{name}'; "
                "it is incomplete or was edited by hand: re-create it"
            )
        return p

    def load_tensors(self, name: str = "tensors.safetensors") -> dict:
        """Torch tensors from a safetensors file."""
        from safetensors.torch import load_file

        try:
            return load_file(str(self.file(name)))
        except UsageError:
            raise
        except Exception as e:  # safetensors raises its own error types
            raise UsageError(f"cannot read {self.path / name}: {e}; re-create the artifact") from e

    def load_npz(self, name: str = "arrays.npz") -> dict[str, np.ndarray]:
        """Numpy arrays from an `.npz` file (never unpickles)."""
        try:
            with np.load(self.file(name), allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except UsageError:
            raise
        except Exception as e:
            raise UsageError(f"cannot read {self.path / name}: {e}; re-create the artifact") from e

    def load_json(self, name: str) -> Any:
        return _read_json(self.file(name))

    def load_jsonl(self, name: str) -> list[dict]:
        rows = []
        with open(self.file(name), encoding="utf-8") as f:
            for i, line in enumerate(f, 1):
                if line.strip():
                    try:
                        rows.append(json.loads(line))
                    except json.JSONDecodeError as e:
                        raise UsageError(f"{self.path / name} line {i}: invalid JSON ({e.msg})") from e
        return rows

    def load_csv(self, name: str) -> list[dict]:
        with open(self.file(name), newline="", encoding="utf-8") as f:
            return list(csv.DictReader(f))


def _read_json(path: Path) -> Any:
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError as e:
        raise UsageError(f"{path} does not exist") from e
    except UnicodeDecodeError as e:
        raise UsageError(f"{path} is not UTF-8 text (byte {e.start}); it is damaged: re-create it") from e
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise UsageError(
            f"{path} is not valid JSON (line {e.lineno}: {e.msg}); it may be truncated: re-create it"
        ) from e


def manifest_sha256(path: str | os.PathLike) -> str:
    """sha256 of an artifact's manifest: the identity recorded by artifacts built from it."""
    return sha256_file(Path(path) / MANIFEST)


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


def is_artifact(path: str | os.PathLike) -> bool:
    return (Path(path) / MANIFEST).is_file()


def load_artifact(
    path: str | os.PathLike,
    kind: str | Iterable[str] | None = None,
    schema: int | None = None,
    what: str = "artifact",
) -> Artifact:
    """Open the artifact at `path`, checking its kind and schema version.

    Args:
        path: the artifact directory.
        kind: the expected kind (or kinds); None accepts any.
        schema: the newest schema version this code reads; a newer one is an error.
        what: how to name the argument in errors (e.g. "--policy").
    """
    p = Path(path)
    if not p.exists():
        raise UsageError(f"{what} {p} does not exist; give the directory an earlier verb wrote")
    if not p.is_dir():
        raise UsageError(f"{what} {p} is a file, not an artifact directory")
    mpath = p / MANIFEST
    if not mpath.is_file():
        raise UsageError(
            f"{what} {p} has no {MANIFEST}: it is not an hrirobust artifact (or its write was "
            "interrupted); re-create it"
        )
    manifest = _read_json(mpath)
    if not isinstance(manifest, dict) or "kind" not in manifest or "schema" not in manifest:
        raise UsageError(f"{mpath} lacks 'kind' or 'schema': not an hrirobust manifest")
    check_manifest(manifest, mpath)
    kinds = [kind] if isinstance(kind, str) else list(kind) if kind is not None else None
    if kinds is not None and manifest["kind"] not in kinds:
        raise UsageError(
            f"{what} {p} is a '{manifest['kind']}' artifact, expected "
            f"{' or '.join(repr(k) for k in kinds)}"
        )
    if schema is not None and int(manifest["schema"]) > schema:
        raise UsageError(
            f"{what} {p} has schema {manifest['schema']} but this hrirobust "
            f"({__version__}) reads up to schema {schema}; upgrade hrirobust"
        )
    art = Artifact(p, manifest)
    for name in manifest.get("files", []):
        art.file(name)
    return art


class ArtifactWriter:
    """Builds an artifact in a temporary sibling directory; see `write_artifact`."""

    def __init__(self, tmp: Path, kind: str, schema: int, config: Any, inputs: Iterable[Any]):
        self.path = tmp
        self.kind = kind
        self.schema = schema
        self.config = _jsonable(config) if config is not None else {}
        self.inputs: dict[str, str] = {}
        for inp in inputs:
            self.add_input(inp)
        self.meta: dict[str, Any] = {}
        self.metrics: dict[str, Any] = {}

    def add_input(self, artifact: Artifact | str | os.PathLike) -> None:
        """Record an input artifact by the sha256 of its manifest."""
        p = artifact.path if isinstance(artifact, Artifact) else Path(artifact)
        self.inputs[str(p)] = manifest_sha256(p)

    def file(self, name: str) -> Path:
        """Path to write a data file of your own (sub-folders are created)."""
        if name == MANIFEST or Path(name).is_absolute() or ".." in Path(name).parts:
            raise ValueError(f"invalid artifact file name {name!r}")
        p = self.path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def save_tensors(self, tensors: Mapping[str, Any], name: str = "tensors.safetensors",
                     metadata: Mapping[str, str] | None = None) -> Path:
        from safetensors.torch import save_file

        p = self.file(name)
        save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, str(p),
                  metadata=dict(metadata) if metadata else None)
        return p

    def save_npz(self, arrays: Mapping[str, np.ndarray], name: str = "arrays.npz") -> Path:
        p = self.file(name)
        with open(p, "wb") as f:
            np.savez_compressed(f, **{k: np.asarray(v) for k, v in arrays.items()})
        return p

    def save_json(self, obj: Any, name: str) -> Path:
        p = self.file(name)
        p.write_text(json.dumps(_jsonable(obj), indent=2) + "\n", encoding="utf-8")
        return p

    def save_jsonl(self, rows: Iterable[Mapping], name: str) -> Path:
        p = self.file(name)
        with open(p, "w", encoding="utf-8") as f:
            for r in rows:
                f.write(json.dumps(_jsonable(r)) + "\n")
        return p

    def save_csv(self, rows: list[Mapping], name: str) -> Path:
        p = self.file(name)
        p.write_text(to_csv(rows), encoding="utf-8")
        return p

    def save_text(self, text: str, name: str) -> Path:
        p = self.file(name)
        p.write_text(text, encoding="utf-8")
        return p

    def _write_manifest(self) -> None:
        files = sorted(
            str(f.relative_to(self.path)) for f in self.path.rglob("*") if f.is_file()
        )
        manifest = {
            "kind": self.kind,
            "schema": self.schema,
            "hrirobust_version": __version__,
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "config": self.config,
            "inputs": self.inputs,
            "files": files,
            "meta": _jsonable(self.meta),
            "metrics": _jsonable(self.metrics),
        }
        data = json.dumps(manifest, indent=2) + "\n"
        with open(self.path / MANIFEST, "w", encoding="utf-8") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def to_csv(rows: list[Mapping]) -> str:
    """Rows of dicts as CSV text (columns in first-seen order)."""
    cols: list[str] = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: _jsonable(v) for k, v in r.items()})
    return buf.getvalue()


def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is an existing file; give a directory path")
    if out.is_dir() and any(out.iterdir()) and not is_artifact(out):
        raise UsageError(
            f"--out {out} is a non-empty directory that is not an artifact; refusing to replace "
            "it: choose another path or remove it"
        )


@contextlib.contextmanager
def write_artifact(
    out: str | os.PathLike,
    kind: str,
    schema: int = 1,
    config: Any = None,
    inputs: Iterable[Any] = (),
) -> Iterator[ArtifactWriter]:
    """Write an artifact atomically.

    Use as::

        with write_artifact(out, "policy", config=cfg, inputs=[env_art]) as w:
            w.save_tensors(state_dict, "policy.safetensors")
            w.meta["obs_dim"] = 11

    The data goes to a temporary sibling of `out`; on a clean exit the manifest is written and
    the directory renamed to `out` (replacing an older artifact there); on an exception the
    temporary directory is removed and `out` is left as it was.
    """
    out = Path(out)
    _check_out(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with writer_lock(out):
        clean_stale(out)
        tmp = Path(tempfile.mkdtemp(prefix=f"{_TMP_PREFIX}{out.name}-", dir=out.parent))
        try:
            writer = ArtifactWriter(tmp, kind, schema, config, inputs)
            yield writer
            writer._write_manifest()
            _replace_dir(tmp, out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


# tempfile's random part: 8 characters of [a-z0-9_]; uuid4().hex[:8] for the moved-aside copy
_RAND = "[a-z0-9_]{8}"


def clean_stale(out: str | os.PathLike) -> list[Path]:
    """Remove what killed writes of `out` left beside it; returns the removed paths.

    Only names that this module makes for `out` are touched: `.tmp-NAME-XXXXXXXX[SUFFIX]`
    (an unfinished write) and `.old-NAME-XXXXXXXX` (an older artifact moved aside). When a kill
    fell between moving the old artifact aside and moving the new one in, `out` is missing and
    the old one is moved back instead of removed. The caller holds `out`'s writer lock, so no
    live writer owns these names.
    """
    out = Path(out)
    if not out.parent.is_dir():
        return []
    name, suffix = re.escape(out.name), re.escape(out.suffix)
    tmp_re = re.compile(rf"^{re.escape(_TMP_PREFIX)}{name}-{_RAND}({suffix})?$")
    old_re = re.compile(rf"^{re.escape(_OLD_PREFIX)}{name}-[0-9a-f]{{8}}$")
    removed = []
    olds = []
    for p in out.parent.iterdir():
        if tmp_re.match(p.name):
            removed.append(p)
        elif old_re.match(p.name):
            olds.append(p)
    if olds and not out.exists() and not out.is_symlink():
        newest = max(olds, key=lambda p: p.stat().st_mtime)
        os.replace(newest, out)
        olds.remove(newest)
    for p in removed + olds:
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
    return removed + olds


def _replace_dir(new: Path, out: Path) -> None:
    """Move `new` to `out`; an existing `out` is moved aside first and removed after."""
    old = None
    if out.exists():
        old = out.parent / f"{_OLD_PREFIX}{out.name}-{uuid.uuid4().hex[:8]}"
        os.replace(out, old)
    try:
        os.replace(new, out)
    except BaseException:
        if old is not None:
            os.replace(old, out)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _umask_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "w") -> Iterator[Any]:
    """Open a temporary sibling of `path` for writing; rename it into place on success.

    For verbs whose output is a single file (a PNG, a JSONL table) rather than an artifact.
    """
    with atomic_path(path) as tmp:
        with open(tmp, mode, encoding=None if "b" in mode else "utf-8") as f:
            yield f


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Like `atomic_file` but yields a temporary path for libraries that write by name
    (matplotlib's `savefig`, video writers). The suffix is kept so formats are inferred."""
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"--out {path} is a directory; give a file path")
    path.parent.mkdir(parents=True, exist_ok=True)
    with writer_lock(path):
        clean_stale(path)
        fd, tmp = tempfile.mkstemp(prefix=f"{_TMP_PREFIX}{path.name}-", suffix=path.suffix, dir=path.parent)
        os.close(fd)
        try:
            yield Path(tmp)
            os.chmod(tmp, _umask_mode())
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise
