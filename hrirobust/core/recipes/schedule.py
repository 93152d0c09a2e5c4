"""Running a recipe: which steps are stale, starting each once its deps are done (through one
executor), and what a step's start and end do to its outs and the lock (claims, clearing,
adopted outs moved aside and put back, partial outs removed)."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import os
import shutil
import signal
import time
import uuid
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from hrirobust.core.errors import UsageError
from hrirobust.core.executors import node_text, not_here
from hrirobust.core.locks import held_elsewhere
from hrirobust.core.recipes.dag import Recipe, Step, step_deps, topological_order
from hrirobust.core.recipes.lock import _entry_outs, _Lock, _lock_entry, path_hash, step_status
from hrirobust.core.recipes.parse import _inside, out_problem
from hrirobust.core.recipes.process import (
    Interrupted,
    _Signals,
    forward_signal,
    run_step,
    step_env,
)


@dataclasses.dataclass
class StepResult:
    name: str
    status: str
    """'ran', 'up to date', 'failed', 'blocked' (a dep failed), 'would run' (dry run)."""
    seconds: float = 0.0
    detail: str = ""
    node: dict[str, str] | None = None
    """The Ray node the step ran on ({"id", "ip"}); None when it ran here without Ray."""


_BROKEN = ("failed", "blocked")


@dataclasses.dataclass
class _Started:
    """A step handed to the executor."""

    step: Step
    t0: float
    before: dict[str, str | None]
    """Hash of each out before the step ran (None: missing), to tell which outs it wrote."""
    claimed: set[str] = dataclasses.field(default_factory=set)
    """The outs this start claimed in the lock (withdrawn if the step fails)."""
    aside: dict[str, Path] = dataclasses.field(default_factory=dict)
    """Adopted outs moved aside before the step: out -> where the original waits."""


def run_recipe(
    recipe: Recipe,
    force: bool = False,
    dry_run: bool = False,
    only: str | None = None,
    jobs: int = 1,
    executor: str = "local",
    address: str | None = None,
    on_event: Callable[[str, Step, StepResult | None], None] | None = None,
    adopt: bool = False,
) -> list[StepResult]:
    """Run the recipe's stale steps in dependency order.

    Args:
        force: run every selected step even when up to date.
        dry_run: report what would run, run nothing.
        only: run just this step.
        jobs: how many independent steps run at once (1: one after another, in this thread).
        executor: "local" (threads launching subprocesses) or "ray" (steps as Ray tasks, on
            whichever nodes have a CPU free; the working directory must be on a filesystem
            every node sees).
        address: the Ray cluster's address (None: start a local Ray).
        on_event: called with ("start" | "done", step, result) for display.
        adopt: let steps replace outs that exist but the recipe did not write (each is moved
            aside before its step and put back if the step fails); without it they are refused.

    Returns:
        One result per selected step, in dependency order.

    Raises:
        UsageError: before any step runs, when the lock's path holds anything but a lock of ours,
            or (without `adopt`) an out of a selected step exists that the recipe did not write;
            on Ray, once a step ran on a node whose files this machine does not see (the
            working directory missing there, or an out it wrote missing here), after the
            running steps were cancelled and undone.
    """
    from hrirobust.core.executors import make_executor

    if jobs < 1:
        raise UsageError(f"--jobs {jobs} must be at least 1")
    selected = _plan(recipe, only)
    lock = _Lock.load(recipe)
    foreign = _foreign_outs(recipe, selected, lock)
    if foreign and not adopt:
        (name, out), more = foreign[0], len(foreign) - 1
        raise UsageError(
            f"{recipe.path}: step '{name}' would replace '{out}', which exists but was not written "
            f"by this recipe (its lock {recipe.lock_path} does not list it)"
            + (f", nor {more} more of its outs" if more else "")
            + "; move it away, or pass --adopt to let the recipe replace it"
        )
    if dry_run:
        return _would_run(recipe, selected, lock.steps, force)
    # Concurrent steps would interleave their output on the terminal, and Ray's is remote.
    capture = jobs > 1 or executor == "ray"
    running: dict[cf.Future, _Started] = {}
    with _Signals() as sigs:
        try:
            with make_executor(executor, jobs, address, kind="thread") as ex:
                sigs.add(ex)  # a signal cancels Ray tasks as well
                try:
                    results = _schedule(recipe, selected, lock, force, ex, jobs, capture,
                                        on_event or (lambda *a: None), running, sigs,
                                        {out for _, out in foreign})
                except BaseException:
                    forward_signal(signal.SIGTERM)  # stop the steps before the executor waits for them
                    ex.interrupt()
                    raise
        except BaseException:
            # Interrupted another way (an exception, a signal in a thread without handlers): the
            # steps still marked running did not finish, so what they wrote is partial.
            for started in running.values():
                _undo(recipe, started, lock)
            with contextlib.suppress(OSError, UsageError):  # keep the error that stopped the run
                lock.save(create=False)
            raise
    if sigs.signum is not None:
        raise Interrupted(sigs.signum)
    return [results[n] for n in selected]


def _plan(recipe: Recipe, only: str | None) -> list[str]:
    """The names of the steps a run covers, in dependency order: all, or just `only` (a step,
    or a template: all of its expanded steps)."""
    if only is None:
        return topological_order(recipe)
    chosen = set(recipe.select(only))  # a UsageError listing the steps when there is no such step
    return [n for n in topological_order(recipe) if n in chosen]


def _foreign_outs(recipe: Recipe, selected: list[str], lock: _Lock) -> list[tuple[str, str]]:
    """(step, out) for each out of the selected steps that exists but the recipe did not write.
    An out that a live writer holds is left to its step, which will not start."""
    by_name = {s.name: s for s in recipe.steps}
    return [(n, o) for n in selected for o in by_name[n].outs
            if os.path.lexists(p := Path(recipe.workdir) / o) and not lock.owns(o)
            and not held_elsewhere(p)]


def _would_run(recipe: Recipe, selected: list[str], lock: Mapping[str, Any],
               force: bool) -> list[StepResult]:
    """The dry run: which selected steps are stale, or downstream of a stale one, and why."""
    edges = step_deps(recipe)
    by_name = {s.name: s for s in recipe.steps}
    stale: set[str] = set()
    results = []
    for n in selected:
        ok, why = step_status(recipe, by_name[n], lock)
        if force or not ok or any(u in stale for u in edges[n]):
            stale.add(n)
            reason = "forced" if force else (why if not ok else "a dep will re-run")
            results.append(StepResult(n, "would run", detail=reason))
        else:
            results.append(StepResult(n, "up to date"))
    return results


def _schedule(recipe: Recipe, selected: list[str], lock: _Lock, force: bool, ex: Any,
              slots: int, capture: bool, notify: Callable, running: dict[cf.Future, _Started],
              sigs: _Signals | None = None, adopted: set[str] = frozenset()) -> dict[str, StepResult]:
    """Start each selected step once the selected steps it depends on are done, at most
    `slots` at a time, until every one has a result. `running` is kept up to date for the
    caller (what to clean up if this is interrupted). Once `sigs` has caught a signal no step
    starts; the running ones end (the signal was forwarded) and are settled as failed.
    `adopted` are the outs, not the recipe's, that the caller let the steps replace."""
    edges = step_deps(recipe)
    by_name = {s.name: s for s in recipe.steps}
    results: dict[str, StepResult] = {}
    cwd, env = str(recipe.workdir), step_env()
    owners = {o: s.name for s in recipe.steps for o in s.outs}

    def settle(name: str, result: StepResult) -> None:
        results[name] = result
        notify("done", by_name[name], result)

    # `selected` is in dependency order and a step waits only for earlier selected steps, so
    # whenever nothing is running the first pending step can be settled or started.
    pending = list(selected)
    while pending or running:
        for n in list(pending):
            ups = [results.get(u) for u in edges[n] if u in selected]
            if any(r is not None and r.status in _BROKEN for r in ups):
                pending.remove(n)
                settle(n, StepResult(n, "blocked", detail="a dependency failed"))
                continue
            if None in ups:
                continue
            if sigs is not None and sigs.signum is not None:
                pending.remove(n)
                settle(n, StepResult(n, "blocked", detail="the run was interrupted"))
                continue
            if len(running) >= slots:
                break
            pending.remove(n)
            step = by_name[n]
            ok, why = step_status(recipe, step, lock.steps)
            if ok and not force:
                settle(n, StepResult(n, "up to date"))
                continue
            busy = next((f"{o} is being written by {h}" for o in step.outs
                         if (h := held_elsewhere(Path(recipe.workdir) / o))), None)
            if busy:  # e.g. the orphan of a killed run: leave it and its outs alone
                settle(n, StepResult(n, "failed", detail=f"not started: {busy}"))
                continue
            started = _start(recipe, step, lock, adopted, owners)
            notify("start", step, StepResult(n, "running", detail=why))
            # With one local job, `submit` runs the step here and returns a finished future.
            running[ex.submit(run_step, step.run, cwd, env, capture, step.outs)] = started
        if not running:
            continue
        done, _ = cf.wait(list(running), return_when=cf.FIRST_COMPLETED)
        for fut in done:
            started = running[fut]
            settle(started.step.name, _finish(recipe, started, fut, lock))
            del running[fut]
    return results


def _start(recipe: Recipe, step: Step, lock: _Lock, adopted: set[str],
           owners: Mapping[str, str]) -> _Started:
    """Ready a stale step to run: claim in the lock the outs it is about to write (before it
    writes anything), move its adopted outs aside and clear the others."""
    started = _Started(step, time.perf_counter(), {o: path_hash(o) for o in step.outs})
    try:
        started.claimed = {o for o in step.outs if not lock.owns(o)}
        if started.claimed:
            lock.claimed |= started.claimed
            lock.save(create=False)
        for o in step.outs:
            p = Path(recipe.workdir) / o
            if o in adopted and os.path.lexists(p):
                aside = p.parent / f".{p.name}.recipe-aside-{uuid.uuid4().hex[:8]}"
                os.rename(p, aside)  # a symlink moves as itself, a folder whole
                started.aside[o] = aside
        _clear_outs(recipe, step, owners)
    except BaseException:  # e.g. an unwritable folder: the step never runs, so nothing is its
        _undo(recipe, started, lock)
        raise
    return started


def _finish(recipe: Recipe, started: _Started, fut: cf.Future, lock: _Lock) -> StepResult:
    """The result of a finished step: on success its lock entry is written (and the originals
    of its adopted outs are dropped), on failure (a forwarded signal included) it is undone
    (`_undo`; its lock entry stays as it was)."""
    step = started.step
    where: dict[str, Any] = {}
    try:
        code, output, where = fut.result()
    except Exception as e:  # the executor itself failed (e.g. a Ray worker died, a cancelled task)
        code, output = 1, f"{type(e).__name__}: {e}"
    secs = time.perf_counter() - started.t0
    node = where.get("node")
    if node is not None and not where.get("cwd", True):
        raise UsageError(f"step '{step.name}' was sent to node {node_text(node)}, which does not "
                         f"have the run's folder {recipe.workdir}: put the run folder on a "
                         "filesystem every node sees (docs/scale.md)")
    if code == 0:
        missing = [o for o in step.outs if not _here(recipe, o)]
        if node is not None and (there := [o for o in missing if o in where.get("outs", ())]):
            raise UsageError(not_here(f"step '{step.name}'", node, there[0]))
        if missing:
            code = 1
            output += f"\nstep '{step.name}' exited 0 but did not create {', '.join(missing)}"
    if code != 0:
        notes = _undo(recipe, started, lock)
        if started.claimed:
            lock.save(create=False)
        detail = "\n".join(x for x in (f"exit code {code}", output.rstrip(), *notes) if x)
        return StepResult(step.name, "failed", secs, detail, node)
    _record(recipe, step, lock)
    for aside in started.aside.values():  # adopted: the recipe's out replaces the original
        _drop(aside)
    return StepResult(step.name, "ran", secs, output, node)


def _here(recipe: Recipe, out: str) -> bool:
    """Whether an out exists on this machine (the runner's), after its step ran."""
    return os.path.exists(Path(recipe.workdir) / out)


def _record(recipe: Recipe, step: Step, lock: _Lock) -> None:
    """Write `step`'s lock entry now, so that a later failure or interruption keeps it."""
    lock.steps[step.name] = _lock_entry(recipe, step)
    names = {s.name for s in recipe.steps}
    for gone in [n for n, e in lock.steps.items()  # the entry of this step under an old name
                 if n not in names and set(_entry_outs(e)) <= set(step.outs) and _entry_outs(e)]:
        del lock.steps[gone]
    lock.claimed -= set(step.outs)  # the entry lists them now
    lock.save()


def _undo(recipe: Recipe, started: _Started, lock: _Lock) -> list[str]:
    """Undo a step that failed or was interrupted: remove the outs it created or changed, put
    back the originals of its adopted outs and withdraw its claims (the caller saves the lock).
    Returns a line for each original that could not be put back."""
    notes = []
    for o in started.step.outs:
        p = Path(recipe.workdir) / o
        if o in started.aside:
            aside = started.aside.pop(o)  # once: a second undo must not remove the original
            _remove(recipe, o)
            try:
                if os.path.lexists(p):  # _remove refused: leave the original where it waits
                    raise FileExistsError(p)
                os.rename(aside, p)
            except OSError:
                notes.append(f"the original of {o} is kept at {aside}")
        elif path_hash(o) != started.before.get(o):
            _remove(recipe, o)
    lock.claimed -= started.claimed
    return notes


def _drop(path: Path) -> None:
    """Remove a file, symlink or folder (an original an adopted out replaced)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _remove(recipe: Recipe, out: str) -> None:
    """Remove one out, checking its bounds again now (a step may have made a path component a
    symlink since the recipe was parsed)."""
    p = Path(recipe.workdir) / out
    if out_problem(out, recipe.workdir, recipe.path, recipe.lock_path) or held_elsewhere(p):
        return
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    elif p.exists() or p.is_symlink():
        p.unlink()


def _clear_outs(recipe: Recipe, step: Step, owners: Mapping[str, str]) -> None:
    """Before a stale step runs, remove its outs left from an earlier run (as DVC does), so an
    append-style step starts from nothing; an out that holds another step's out is kept."""
    for o in step.outs:
        if any(n != step.name and _inside(other, o) for other, n in owners.items()):
            continue
        _remove(recipe, o)
