"""Atomic replacement on disk: a new file or directory appears at its path complete or not at all.

What is written goes to a temporary sibling (`.tmp-NAME-XXXXXXXX`) and is renamed into place only
when complete; an existing directory is moved aside (`.old-NAME-XXXXXXXX`) for the rename and
removed after. The writer holds the path's writer lock (`core.locks`) throughout, and first
removes what killed writes of the same path left beside it (`clean_stale`). `core.artifacts`
builds `write_artifact` on `atomic_dir`; verbs whose output is one file use `atomic_file` or
`atomic_path`.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from hrirobust.core.errors import UsageError
from hrirobust.core.locks import writer_lock

_TMP_PREFIX = ".tmp-"
_OLD_PREFIX = ".old-"


@contextlib.contextmanager
def atomic_dir(out: str | os.PathLike) -> Iterator[Path]:
    """A temporary sibling directory of `out` to fill; on a clean exit it is renamed to `out`
    (replacing what was there), on an exception it is removed and `out` is left as it was."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with writer_lock(out):
        clean_stale(out)
        tmp = Path(tempfile.mkdtemp(prefix=f"{_TMP_PREFIX}{out.name}-", dir=out.parent))
        try:
            yield tmp
            _replace_dir(tmp, out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


# tempfile's random part: 8 characters of [a-z0-9_]; uuid4().hex[:8] for the moved-aside copy
_RAND = "[a-z0-9_]{8}"


def clean_stale(out: str | os.PathLike) -> list[Path]:
    """Remove what killed writes of `out` left beside it; returns the removed paths.

    Only names that this module makes for `out` are touched: `.tmp-NAME-XXXXXXXX[SUFFIX]`
    (an unfinished write) and `.old-NAME-XXXXXXXX` (an older directory moved aside). When a kill
    fell between moving the old directory aside and moving the new one in, `out` is missing and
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
