"""File artifacts: a directory with `manifest.json` plus data files, written atomically.

An artifact is what every verb reads and writes. The manifest records the kind, the schema
version, the hrirobust version, the resolved config, the sha256 of each input artifact's
manifest and the creation time, so an artifact describes itself and its provenance.

Writes go to a temporary sibling directory (`core.atomic`); the manifest is written last and the
directory is renamed into place only when complete, so a killed writer never leaves a directory
that loads, and an existing artifact is replaced only by a complete new one. A writer holds the
out's writer lock (`core.locks`) while it writes, and first removes what killed writes of the
same out left beside it (`clean_stale`).

One concern: the artifact itself (its manifest, reading and writing it). The checks loaders
and writers make before they trust data live in `core.artifact_checks`, atomic replacement in
`core.atomic`; both are re-exported here, where callers import them from.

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
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from hrirobust import __version__
from hrirobust.core.artifact_checks import (
    MANIFEST,
    MANIFEST_LIMIT,
    artifact_kind,
    check_arrays,
    check_manifest,
    check_out,
    enclosing_artifact,
    inside,
    is_artifact,
    is_ours,
    load_state,
    replacing_other_kinds,
    short_repr,
)
from hrirobust.core.atomic import atomic_dir, atomic_file, atomic_path, clean_stale
from hrirobust.core.errors import UsageError

__all__ = [
    "MANIFEST", "MANIFEST_LIMIT", "Artifact", "ArtifactWriter", "artifact_kind", "atomic_file",
    "atomic_path", "check_arrays", "check_manifest", "check_out", "clean_stale", "enclosing_artifact",
    "inside", "is_artifact", "is_ours", "load_artifact", "load_state", "manifest_sha256",
    "replacing_other_kinds", "sha256_file", "to_csv", "write_artifact",
]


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

    def need(self, key: str, types: type | tuple[type, ...] = object) -> Any:
        """The manifest value at the dotted `key` (e.g. "meta.obs_dim"), checked against `types`:
        a missing or mistyped key is a UsageError naming the manifest and the key."""
        value: Any = self.manifest
        for part in key.split("."):
            if not isinstance(value, dict) or part not in value:
                raise UsageError(f"{self.path / MANIFEST}: '{key}' is missing; the manifest was edited or "
                                 f"damaged: re-create the {self.kind} artifact")
            value = value[part]
        types = types if isinstance(types, tuple) else (types,)
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            want = " or ".join(t.__name__ for t in types)
            raise UsageError(f"{self.path / MANIFEST}: '{key}' is {short_repr(value)}, not a {want}; the manifest "
                             f"was edited or damaged: re-create the {self.kind} artifact")
        return value

    @contextlib.contextmanager
    def reading(self, key: str) -> Iterator[None]:
        """Run code that builds objects from manifest key `key` (a spec, a space, a shape): the
        errors a damaged value raises there (KeyError, TypeError, ValueError, torch's RuntimeError
        for a generator state of the wrong size, ...) become one-line UsageErrors naming the
        manifest and the key."""
        try:
            yield
        except UsageError:
            raise
        except (KeyError, TypeError, ValueError, IndexError, AttributeError, OverflowError, RuntimeError) as e:
            first = str(e).splitlines()[0] if str(e) else ""
            raise UsageError(f"{self.path / MANIFEST}: '{key}' is damaged ({type(e).__name__}: {first[:80]}); "
                             f"re-create the {self.kind} artifact") from e

    def file(self, name: str) -> Path:
        """Path of a data file inside the artifact, with a clear error when it is missing or when
        `name` (from a manifest, a member name) would reach outside the artifact."""
        p = inside(self.path, name, f"artifact {self.path} ({self.kind})")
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

    def load_npz(self, name: str = "arrays.npz",
                 shapes: Mapping[str, tuple[int | str | None, ...]] | None = None) -> dict[str, np.ndarray]:
        """Numpy arrays from an `.npz` file (never unpickles), checked against `shapes` when given
        (see `check_arrays`)."""
        try:
            with np.load(self.file(name), allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except UsageError:
            raise
        except Exception as e:
            raise UsageError(f"cannot read {self.path / name}: {e}; re-create the artifact") from e
        if shapes is not None:
            check_arrays(arrays, shapes, self.path / name)
        return arrays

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
                    except RecursionError:
                        raise UsageError(f"{self.path / name} line {i}: JSON nested too deeply") from None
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
    except RecursionError:
        raise UsageError(f"{path} nests its JSON too deeply to be a file hrirobust wrote; re-create it") from None
    except json.JSONDecodeError as e:
        raise UsageError(
            f"{path} is not valid JSON (line {e.lineno}: {e.msg}); it may be truncated: re-create it"
        ) from e


def manifest_sha256(path: str | os.PathLike) -> str:
    """sha256 of an artifact's manifest: the identity recorded by artifacts built from it."""
    return sha256_file(Path(path) / MANIFEST)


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
        raise UsageError(f"{what} {mpath} lacks 'kind' or 'schema': not an hrirobust manifest")
    check_manifest(manifest, mpath)
    if not is_ours(manifest):
        raise UsageError(f"{what} {mpath} lacks 'hrirobust_version': not an hrirobust manifest")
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
    check_out(out, kind)
    with atomic_dir(out) as tmp:
        writer = ArtifactWriter(tmp, kind, schema, config, inputs)
        yield writer
        writer._write_manifest()
