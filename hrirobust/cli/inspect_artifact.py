"""`hrirobust inspect DIR`: what an artifact is, how it was made, and what it measured."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from hrirobust.cli.options import Format
from hrirobust.cli.output import check_format, emit, emit_rows

ORDER = 88


def register(app: typer.Typer) -> None:
    @app.command("inspect", rich_help_panel="Glue", short_help="Show an artifact's manifest, files and metrics.")
    def inspect(
        path: Annotated[Path, typer.Argument(help="Artifact directory.", show_default=False)],
        kind: Annotated[Optional[str], typer.Option("--kind", help="Fail unless the artifact is of this kind.")] = None,
        fmt: Format = "human",
    ) -> None:
        """Show an artifact's kind, schema, version, creation time, inputs, files and metrics;
        the manifest is checked as any verb checks it on load.

        Example: hrirobust inspect runs/quickstart/expert --kind policy
        """
        from hrirobust.core.artifacts import load_artifact

        fmt = check_format(fmt)
        art = load_artifact(path, kind, what="artifact")
        m = art.manifest
        members = None
        from hrirobust.humans import POPULATION_KIND

        if m["kind"] == POPULATION_KIND:
            from hrirobust.humans.population import member_table

            members = member_table(path)
        if fmt == "json":
            emit(m if members is None else {**m, "members": members}, fmt)
            return
        summary = {
            "path": str(art.path), "kind": m["kind"], "schema": m["schema"],
            "hrirobust_version": m.get("hrirobust_version"), "created": m.get("created"),
            "files": ", ".join(m.get("files", [])),
            "inputs": ", ".join(f"{k} ({v[:12]})" for k, v in m.get("inputs", {}).items()) or "-",
        }
        summary.update({f"metric {k}": v for k, v in m.get("metrics", {}).items()})
        emit(summary, fmt)
        if members is not None:
            emit_rows(members, fmt, title="members")
