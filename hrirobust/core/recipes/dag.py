"""The recipe as a DAG: its steps (`Step`, `Recipe`), the edges their deps give, and an order
that respects them."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hrirobust.core.errors import UsageError


@dataclasses.dataclass(frozen=True)
class Step:
    """One recipe step after variable substitution."""

    name: str
    run: str
    deps: tuple[str, ...] = ()
    outs: tuple[str, ...] = ()
    line: int = 0
    """Line of the step in its recipe file (1-based; 0 when unknown)."""
    group: str = ""
    """The template (`foreach`/`matrix`) this step was expanded from ("": a plain step)."""


@dataclasses.dataclass(frozen=True)
class Recipe:
    path: Path
    vars: dict[str, Any]
    steps: tuple[Step, ...]
    lock_path: Path
    workdir: Path = dataclasses.field(default_factory=Path.cwd)
    """Where the steps run; every out lies inside it."""
    groups: Mapping[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    """Each `foreach`/`matrix` template's name -> the names of its expanded steps."""

    def step(self, name: str) -> Step:
        for s in self.steps:
            if s.name == name:
                return s
        raise UsageError(
            f"--only {name!r}: no such step in {self.path}; steps: "
            + ", ".join(s.name for s in self.steps)
            + (f"; templates: {', '.join(self.groups)}" if self.groups else "")
        )

    def select(self, name: str) -> list[str]:
        """The steps `name` stands for: that step, or every expansion of the template `name`."""
        if name in self.groups and not any(s.name == name for s in self.steps):
            return list(self.groups[name])
        return [self.step(name).name]


def step_deps(recipe: Recipe) -> dict[str, list[str]]:
    """For each step, the names of the steps it depends on (checks that every dep is known)."""
    producer: dict[str, str] = {}
    for s in recipe.steps:
        for o in s.outs:
            if o in producer:
                raise UsageError(f"{recipe.path}: '{o}' is an out of both '{producer[o]}' and '{s.name}'")
            producer[o] = s.name
    names = {s.name for s in recipe.steps}
    edges: dict[str, list[str]] = {}
    for s in recipe.steps:
        ups: list[str] = []
        for d in s.deps:
            nd = os.path.normpath(d)
            if d in names:
                up = d
            elif nd in producer:
                up = producer[nd]
            else:
                # a dep inside another step's out (e.g. out/model/weights.safetensors)
                up = next((producer[o] for o in producer if nd.startswith(o + os.sep)), None)
                if up is None:
                    if not os.path.exists(d):
                        raise UsageError(
                            f"{recipe.path} line {s.line}: step '{s.name}' depends on '{d}', which "
                            "is neither a step, another step's out, nor an existing path"
                        )
                    continue
            if up == s.name:
                raise UsageError(f"{recipe.path}: step '{s.name}' depends on its own out '{d}' (a cycle)")
            if up not in ups:
                ups.append(up)
        edges[s.name] = ups
    return edges


def topological_order(recipe: Recipe) -> list[str]:
    """Step names in an order that respects deps; a cycle is a UsageError naming it."""
    edges = step_deps(recipe)
    order: list[str] = []
    state: dict[str, int] = {}  # 1 visiting, 2 done

    def visit(n: str, stack: list[str]) -> None:
        if state.get(n) == 2:
            return
        if state.get(n) == 1:
            cycle = stack[stack.index(n):] + [n]
            raise UsageError(f"{recipe.path}: steps form a cycle: {' -> '.join(cycle)}")
        state[n] = 1
        for up in edges[n]:
            visit(up, stack + [n])
        state[n] = 2
        order.append(n)

    for s in recipe.steps:
        visit(s.name, [])
    return order


def dep_paths(recipe: Recipe, step: Step) -> list[str]:
    """The paths a step's deps stand for: a step name stands for that step's outs."""
    by_name = {s.name: s for s in recipe.steps}
    out: list[str] = []
    for d in step.deps:
        for p in (by_name[d].outs if d in by_name else (d,)):
            if p not in out:
                out.append(p)
    return out
