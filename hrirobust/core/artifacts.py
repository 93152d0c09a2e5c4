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
import contextvars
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
            raise UsageError(f"{self.path / MANIFEST}: '{key}' is {_short(value)}, not a {want}; the manifest "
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


def inside(root: str | os.PathLike, name: str, what: str) -> Path:
    """`root / name`, refused (UsageError) unless it stays inside `root` after resolving `..`
    and symbolic links: names read from manifests and member names are data, not paths."""
    root = Path(root)
    if not isinstance(name, str) or not name or Path(name).is_absolute() or ".." in Path(name).parts:
        raise UsageError(f"{what}: the name {_short(name)} is not a relative path inside it; the artifact "
                         "was edited or damaged: re-create it")
    p = root / name
    real_root = os.path.realpath(root)
    real = os.path.realpath(p)
    if real != real_root and not real.startswith(real_root.rstrip(os.sep) + os.sep):
        raise UsageError(f"{what}: {name} leads outside the artifact (to {real}); re-create it")
    return p


def _short(value: Any, limit: int = 60) -> str:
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
