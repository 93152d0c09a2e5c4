"""`hrirobust recipe run|show`: run YAML pipelines of verbs, re-running only what changed."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from hrirobust.cli.options import Format
from hrirobust.cli.output import check_format, console, emit_rows
from hrirobust.core.config import parse_sets
from hrirobust.core.errors import UsageError
from hrirobust.core.executors import EXECUTORS, node_text

ORDER = 80

RecipeFile = Annotated[Path, typer.Argument(help="Recipe YAML file.", show_default=False)]
VarSets = Annotated[
    Optional[list[str]], typer.Option("--set", help="Override a recipe var: --set var=value (repeatable).")
]


def register(app: typer.Typer) -> None:
    group = typer.Typer(help="Run and inspect recipes: YAML pipelines of hrirobust verbs.",
                        no_args_is_help=True)
    app.add_typer(group, name="recipe", rich_help_panel="Glue", short_help="Run and inspect recipes (YAML pipelines of verbs).")

    @group.command("run", short_help="Run a recipe's steps, skipping unchanged ones.")
    def run(
        file: RecipeFile,
        sets: VarSets = None,
        force: Annotated[bool, typer.Option("--force", help="Run steps even when up to date.")] = False,
        adopt: Annotated[bool, typer.Option(
            "--adopt", help="Let steps replace outs that exist but this recipe did not write "
            "(each is set aside and put back if its step fails).")] = False,
        dry_run: Annotated[bool, typer.Option("--dry-run", help="Show what would run; run nothing.")] = False,
        only: Annotated[Optional[str], typer.Option("--only", help="Run only this step, or every step of a foreach/matrix template (TEMPLATE: all of TEMPLATE@KEY).")] = None,
        jobs: Annotated[int, typer.Option("--jobs", "-j", help="Independent steps run at once (with --executor ray: across the cluster's nodes).")] = 1,
        executor: Annotated[str, typer.Option("--executor", help="local or ray.")] = "local",
        address: Annotated[Optional[str], typer.Option("--address", help="Ray cluster address, HOST:PORT of its head (with --executor ray; default: start a local Ray). The run's folder must be on a filesystem every node sees (docs/scale.md).")] = None,
        fmt: Format = "human",
    ) -> None:
        """Run the recipe's steps in dependency order, skipping those whose command, deps and
        outs are unchanged since they last succeeded.

        Example: hrirobust recipe run recipes/quickstart.yaml --set out=runs/qs --jobs 2
        """
        from rich.markup import escape

        from hrirobust.core.recipes import Interrupted, load_recipe, run_recipe

        fmt = check_format(fmt)
        if executor not in EXECUTORS:
            raise UsageError(f"--executor {executor!r} is not one of {', '.join(EXECUTORS)}")
        if jobs < 1:
            raise UsageError(f"--jobs {jobs} must be at least 1")
        recipe = load_recipe(file, parse_sets(sets or [], raw=True))
        err = console(stderr=True)
        human = fmt == "human"

        def on_event(kind, step, result):
            if not human:
                return
            # commands and details are printed as written, not read as rich markup ([q1, q2])
            name, detail = escape(step.name), escape(result.detail)
            if kind == "start":
                err.print(f"[bold cyan]▶ {name}[/] ({detail}): {escape(step.run)}")
            elif result.status == "ran":
                if result.detail:
                    sys.stderr.write(result.detail.rstrip() + "\n")
                where = f" on node {escape(node_text(result.node))}" if result.node else ""
                err.print(f"[green]✓ {name}[/] {result.seconds:.1f}s{where}")
            elif result.status == "up to date":
                err.print(f"[dim]- {name}: up to date[/]")
            elif result.status == "failed":
                err.print(f"[bold red]✗ {name} failed[/] ({result.seconds:.1f}s): {detail}")
            elif result.status == "blocked":
                err.print(f"[yellow]⊘ {name}: not run, {detail}[/]")

        try:
            results = run_recipe(recipe, force=force, dry_run=dry_run, only=only, jobs=jobs,
                                 executor=executor, address=address, on_event=on_event, adopt=adopt)
        except Interrupted as e:  # the steps were stopped and cleaned up; exit as the signal would
            sys.stderr.write(f"hrirobust: {e}; the running steps were stopped and their partial outs removed\n")
            raise typer.Exit(128 + e.signum) from None
        rows = [{"step": r.name, "status": r.status, "seconds": round(r.seconds, 2),
                 **({"why": r.detail} if r.status == "would run" else {}),
                 **({"node": (r.node or {}).get("id", ""), "node_ip": (r.node or {}).get("ip", "")}
                    if executor == "ray" and not dry_run else {})} for r in results]
        emit_rows(rows, fmt, title=None if not human else f"{file}")
        failed = [r.name for r in results if r.status in ("failed", "blocked")]
        if failed:
            if human:
                err.print(f"[bold red]{len(failed)} step(s) did not complete: {escape(', '.join(failed))}[/]")
            raise typer.Exit(1)

    @group.command("show", short_help="Show a recipe's DAG and which steps are up to date.")
    def show(file: RecipeFile, sets: VarSets = None, fmt: Format = "human") -> None:
        """Show the recipe's DAG (each step, with foreach/matrix templates expanded, and what it
        depends on) and which steps are up to date.

        Example: hrirobust recipe show recipes/quickstart.yaml --set out=runs/qs
        """
        from hrirobust.core.recipes import (
            load_recipe,
            read_lock,
            step_deps,
            step_status,
            topological_order,
        )

        fmt = check_format(fmt)
        recipe = load_recipe(file, parse_sets(sets or [], raw=True))
        lock = read_lock(recipe.lock_path)
        edges = step_deps(recipe)
        by_name = {s.name: s for s in recipe.steps}
        rows = []
        for n in topological_order(recipe):
            ok, why = step_status(recipe, by_name[n], lock)
            rows.append({"step": n, "after": ", ".join(edges[n]) or "-",
                         "status": "up to date" if ok else f"stale ({why})",
                         "outs": ", ".join(by_name[n].outs) or "-"})
        emit_rows(rows, fmt, title=f"{file} (lock: {recipe.lock_path})" if fmt == "human" else None)
