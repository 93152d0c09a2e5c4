"""`hrirobust rigid-naturalness`: train and score a RIGID naturalness measure (thesis ch. 6)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from hrirobust.cli.options import ConfigFile, Format, Out, Seed, Sets
from hrirobust.cli.output import check_format, emit

ORDER = 46

Opt = typer.Option


def register(app: typer.Typer) -> None:
    @app.command("rigid-naturalness", rich_help_panel="RIGID", short_help="Train and score a naturalness measure.")
    def rigid_naturalness(
        out: Out,
        canonical: Annotated[Path, Opt("--canonical", help="Canonical pair-trajectories artifact (pair-rollout of the synthetic human with its robot).", show_default=False)],
        other: Annotated[Optional[Path], Opt("--other", help="Pair-trajectories artifact to score against the canonical one (default: the canonical states jittered by --baseline-noise std).")] = None,
        method: Annotated[Optional[str], Opt("--method", help="Naturalness measure: lsgan, kl or mmd. [default: lsgan]", show_default=False)] = None,
        steps: Annotated[Optional[int], Opt("--steps", help="Discriminator updates (mmd: one). [default: 500]", show_default=False)] = None,
        heldout: Annotated[Optional[float], Opt("--heldout", help="Fraction of each set's episodes held out and scored. [default: 0.25]", show_default=False)] = None,
        baseline_noise: Annotated[Optional[float], Opt("--baseline-noise", help="Without --other: jitter of the baseline, in canonical standard deviations per feature. [default: 1.0]", show_default=False)] = None,
        seed: Seed = None,
        config: ConfigFile = None,
        sets: Sets = None,
        fmt: Format = "human",
    ) -> None:
        """Train a naturalness measure (LS-GAN / chi^2, logistic / KL, or MMD; thesis §6.2-6.4)
        on the key features (robot pose, velocities, contact forces) of a canonical two-agent
        rollout against another rollout's, or against a jittered copy of the canonical states,
        and score held-out episodes of both: naturalness = fraction of states classed
        canonical. Writes a "rigid-naturalness" artifact with the measure and per-state scores.

        Example: hrirobust rigid-naturalness --canonical runs/canonical --other runs/adv-rollout
        --method lsgan --out runs/naturalness
        """
        from hrirobust.core.config import resolve_config
        from hrirobust.rigid.naturalness import NaturalnessConfig, score_naturalness

        fmt = check_format(fmt)
        cfg = resolve_config(NaturalnessConfig, config, sets or [], method=method, steps=steps, heldout=heldout,
                             baseline_noise=baseline_noise, seed=seed)
        metrics = score_naturalness(cfg, canonical, out, other)
        emit({"out": str(out), **metrics}, fmt, title="rigid-naturalness")
