"""Shared option aliases, so every verb spells the common flags the same way."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

Out = Annotated[Path, typer.Option("--out", "-o", help="Output artifact directory.")]
OutFile = Annotated[Path, typer.Option("--out", "-o", help="Output file.")]
Seed = Annotated[Optional[int], typer.Option("--seed", help="Random seed (same seed, same artifact).")]
ConfigFile = Annotated[
    Optional[Path], typer.Option("--config", "-c", help="YAML file of config keys for this verb.")
]
Sets = Annotated[
    Optional[list[str]],
    typer.Option("--set", help="Override one config key: --set key=value (repeatable)."),
]
Device = Annotated[
    Optional[str], typer.Option("--device", help="Torch device: cpu, cuda, cuda:N or auto.")
]
Format = Annotated[
    str, typer.Option("--format", help="Output format: human or json.", case_sensitive=False)
]
Quick = Annotated[bool, typer.Option("--quick", help="A short run for smoke checks.")]
Json = Annotated[bool, typer.Option("--json", help="Print a machine-readable JSON last line.")]
