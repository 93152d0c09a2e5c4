"""The lock file: content hashes of deps and outs, the lock's format, what a step's entry
records, whether a step is up to date, and which outs the recipe owns (entries and claims)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from hrirobust.core.artifacts import MANIFEST, atomic_file, sha256_file
from hrirobust.core.errors import UsageError
from hrirobust.core.recipes.dag import Recipe, Step, dep_paths
from hrirobust.core.recipes.parse import _inside

LOCK_VERSION = 2
"""2: artifacts are identified by their manifest less its creation time."""
LOCK_KIND = "hrirobust-recipe-lock"
"""The mark of a lock file, so that a run writes only over a lock of its own."""


def path_hash(p: str | os.PathLike) -> str | None:
    """A content hash of a file or directory (None when missing).

    An artifact directory is identified by its manifest less its creation time (the manifest
    lists its files and the inputs' identities, so the same content gives the same hash);
    other directories by the hashes of all their files.
    """
    p = Path(p)
    if p.is_file():
        return "file:" + sha256_file(p)
    if p.is_dir():
        if (p / MANIFEST).is_file():
            return "artifact:" + artifact_identity(p)
        h = hashlib.sha256()
        for f in sorted(x for x in p.rglob("*") if x.is_file()):
            h.update(str(f.relative_to(p)).encode())
            h.update(sha256_file(f).encode())
        return "dir:" + h.hexdigest()
    return None


def artifact_identity(path: str | os.PathLike) -> str:
    """sha256 of an artifact's manifest without its `created` time, with each listed data file's
    sha256 (a manifest that does not parse is hashed as bytes)."""
    p = Path(path)
    try:
        manifest = json.loads((p / MANIFEST).read_text(encoding="utf-8"))
    except (ValueError, OSError, RecursionError):
        return sha256_file(p / MANIFEST)
    if not isinstance(manifest, dict):
        return sha256_file(p / MANIFEST)
    manifest.pop("created", None)
    files = manifest.get("files")
    if isinstance(files, list):
        manifest["files"] = {str(f): (sha256_file(p / str(f)) if (p / str(f)).is_file() else None)
                             for f in files}
    return hashlib.sha256(json.dumps(manifest, sort_keys=True).encode()).hexdigest()


def command_hash(step: Step) -> str:
    return hashlib.sha256(step.run.encode()).hexdigest()


def _parse_lock(path: Path) -> dict[str, Any] | None:
    """The content of the lock file at `path` (None: there is none).

    Raises:
        UsageError: the path holds something that is not a lock of ours (a directory, a symlink,
            a user's file), which a run must never write over.
    """
    if not os.path.lexists(path):
        above = path.parent
        while not os.path.lexists(above) and above != above.parent:
            above = above.parent
        if not above.is_dir():  # the lock could never be written there
            raise UsageError(f"lock {path}: {above} is not a directory; name another file with 'lock:'")
        return None
    kind = "a symlink" if path.is_symlink() else "a directory" if path.is_dir() else (
        "" if path.is_file() else "not a regular file")
    if kind:
        raise UsageError(f"lock {path} is {kind}; a recipe's lock is a file it writes: name another "
                         "file with 'lock:'")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        data = None
    if not _is_lock(data):
        raise UsageError(f"lock {path} exists and is not a hrirobust recipe lock, so a run would write "
                         "over it; move it away, or name another file with 'lock:'")
    return data


def _is_lock(data: Any) -> bool:
    """Whether parsed JSON is a lock of ours: marked with `LOCK_KIND`, or the unmarked
    `{"version", "steps"}` that runs wrote before the mark."""
    if not isinstance(data, dict) or not isinstance(data.get("steps"), dict):
        return False
    if not all(isinstance(e, dict) for e in data["steps"].values()):
        return False
    if data.get("kind") == LOCK_KIND:
        return isinstance(data.get("claimed", []), list)
    return set(data) == {"version", "steps"} and isinstance(data["version"], int)


def read_lock(path: Path) -> dict[str, Any]:
    """The step entries of the lock at `path`: {} when there is none, it is of another version
    (its steps re-run) or it is not a lock of ours."""
    try:
        data = _parse_lock(Path(path))
    except UsageError:
        return {}
    if data is None or data.get("version") != LOCK_VERSION:
        return {}
    return data["steps"]


def write_lock(path: Path, steps: Mapping[str, Any], claimed: Iterable[str] = ()) -> None:
    """Write a lock: the entries of `steps` and the outs `claimed` by steps that started."""
    data: dict[str, Any] = {"kind": LOCK_KIND, "version": LOCK_VERSION, "steps": dict(steps)}
    if claimed:
        data["claimed"] = sorted(claimed)
    with atomic_file(path) as f:
        json.dump(data, f, indent=2, sort_keys=True)
        f.write("\n")


def _entry_outs(entry: Mapping[str, Any]) -> list[str]:
    """The outs a lock entry lists."""
    outs = entry.get("outs")
    return [str(o) for o in outs] if isinstance(outs, dict) else []


@dataclasses.dataclass
class _Lock:
    """A run's lock: the entries of the steps that succeeded and the outs claimed by steps
    that started and have not ended (what a killed run left is still the recipe's)."""

    path: Path
    root: str
    steps: dict[str, Any]
    claimed: set[str]

    @classmethod
    def load(cls, recipe: Recipe) -> _Lock:
        """The recipe's lock (empty when there is none); a UsageError when its path holds
        anything but a lock of ours."""
        data = _parse_lock(recipe.lock_path) or {}
        steps = dict(data.get("steps", {}))
        claimed = {str(c) for c in data.get("claimed", [])}
        if data and data.get("version") != LOCK_VERSION:
            # entries of another version are stale (their steps re-run), but their outs are ours
            claimed |= {o for e in steps.values() for o in _entry_outs(e)}
            steps = {}
        return cls(recipe.lock_path, str(recipe.workdir), steps, claimed)

    def owns(self, out: str) -> bool:
        """Whether `out` is, or lies inside, an out the recipe wrote."""
        mine = self.claimed.union(*(_entry_outs(e) for e in self.steps.values()))
        path = os.path.normpath(os.path.join(self.root, out))
        return any(_inside(path, os.path.normpath(os.path.join(self.root, m))) for m in mine)

    def save(self, create: bool = True) -> None:
        """Write the lock (an empty one is removed). With `create` False it is written only
        where its folder exists: a claim must not make the folder a step is about to make."""
        if not self.steps and not self.claimed:
            if os.path.lexists(self.path):
                self.path.unlink()  # ours: `load` checked it
        elif create or self.path.parent.is_dir():
            write_lock(self.path, self.steps, self.claimed)


def step_status(recipe: Recipe, step: Step, lock: Mapping[str, Any]) -> tuple[bool, str]:
    """(up_to_date, reason) of a step against its lock entry and the files now on disk."""
    entry = lock.get(step.name) or _renamed_entry(step, lock)
    if entry is None:
        return False, "never ran"
    if entry.get("cmd") != command_hash(step):
        return False, "command changed"
    deps = {d: path_hash(d) for d in dep_paths(recipe, step) if os.path.exists(d)}
    if deps != entry.get("deps", {}):
        return False, "deps changed"
    for o in step.outs:
        h = path_hash(o)
        if h is None:
            return False, f"out {o} missing"
        if entry.get("outs", {}).get(o) != h:
            return False, f"out {o} changed"
    return True, "up to date"


def _renamed_entry(step: Step, lock: Mapping[str, Any]) -> Mapping[str, Any] | None:
    """The lock entry of `step` under another name: one with its command and exactly its outs
    (no two steps share an out, so it is this step renamed, e.g. pasted steps rewritten as a
    template, whose expansions need not run again)."""
    cmd, outs = command_hash(step), set(step.outs)
    return next((e for e in lock.values()
                 if isinstance(e, dict) and e.get("cmd") == cmd and set(_entry_outs(e)) == outs), None)


def _lock_entry(recipe: Recipe, step: Step) -> dict[str, Any]:
    return {
        "cmd": command_hash(step),
        "deps": {d: path_hash(d) for d in dep_paths(recipe, step) if os.path.exists(d)},
        "outs": {o: path_hash(o) for o in step.outs},
    }
