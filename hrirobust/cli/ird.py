"""`hrirobust ird-propose | ird-experiment | ird-render`: assisted reward design (thesis ch. 4)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from hrirobust.cli.options import ConfigFile, Format, Out, OutFile, Seed, Sets
from hrirobust.cli.output import check_format, emit, emit_rows, install_progress
from hrirobust.core.config import resolve_config
from hrirobust.core.errors import UsageError

ORDER = 30

Method = Annotated[Optional[str], typer.Option("--method", help="infogain, random or difficulty.")]
Particles = Annotated[Optional[int], typer.Option("--particles", help="Particles of the belief (N_p).")]
Candidates = Annotated[Optional[int], typer.Option("--candidates", help="Candidate environments per proposal (N_cand).")]


def register(app: typer.Typer) -> None:
    @app.command("ird-propose", rich_help_panel="Assisted reward design", short_help="Update the reward belief and propose an environment.")
    def ird_propose(
        history: Annotated[Path, typer.Option("--history", help="Design history YAML (mode, designs: env + weights).")],
        out: Out,
        method: Method = None,
        particles: Particles = None,
        candidates: Candidates = None,
        interactive: Annotated[bool, typer.Option("--interactive", help="Loop at the terminal: propose, read your weights, repeat.")] = False,
        rounds: Annotated[int, typer.Option("--rounds", help="With --interactive: at most this many proposals.")] = 10,
        seed: Seed = None,
        config: ConfigFile = None,
        sets: Sets = None,
        fmt: Format = "human",
    ) -> None:
        """Update the belief over the true reward from the designs so far and propose the next
        environment: writes proposal.yaml (ready for your weights), proposal.png (with the
        MAP trajectory), posterior.json and scores.csv under --out.

        Example: hrirobust ird-propose --history design.yaml --method infogain --particles 500 --candidates 64 --out runs/next
        """
        import time

        import numpy as np

        from hrirobust.ird.acquisition import check_method
        from hrirobust.ird.designer import TerminalDesigner
        from hrirobust.ird.history import load_history, write_history
        from hrirobust.ird.loop import DesignConfig, DesignState, design_loop
        from hrirobust.ird.proposal import Rounds, write_proposal

        fmt = check_format(fmt)
        install_progress(fmt)
        method = check_method(method or "infogain")
        cfg = resolve_config(DesignConfig, config, sets or [], particles=particles, candidates=candidates)
        hist = load_history(history)
        rng = np.random.default_rng(seed if seed is not None else 0)
        t0 = time.perf_counter()
        state = DesignState.from_history(hist, cfg, rng)
        if not interactive:
            prop = state.propose(method, rng)
            seconds = time.perf_counter() - t0
            write_proposal(out, state, prop, method, {"seconds": seconds})
            emit({"out": str(out), "method": method, "designs": len(hist.designs),
                  "best_score": float(prop.scores.max()), "seconds": round(seconds, 2),
                  **{f"map_{k}": round(v, 3) for k, v in prop.map_weights.items()}}, fmt)
            return
        saved = out.parent / f"{out.name}.history.yaml"
        kept = Rounds(out)  # every round's proposal and picture is kept; --out holds the latest
        designer = TerminalDesigner(sys.stdin, sys.stderr if fmt == "json" else sys.stdout)
        design_loop(designer, state, method, rng, max(1, rounds),
                    on_proposal=lambda prop: kept.save(state, prop, method),
                    on_answer=lambda s, _ess: write_history(saved, s.history))
        emit({"out": str(out), "designs": len(state.history.designs), "history": str(saved),
              "rounds": str(kept.dir)}, fmt)

    @app.command("ird-experiment", rich_help_panel="Assisted reward design", short_help="Run the simulated-designer experiment (thesis §4.3).")
    def ird_experiment(
        out: Out,
        methods: Annotated[Optional[str], typer.Option("--methods", help="Comma-separated: infogain,random,difficulty.")] = None,
        mode: Annotated[Optional[str], typer.Option("--mode", help="joint, independent or both.")] = None,
        iterations: Annotated[Optional[int], typer.Option("--iterations", help="Proposals after the initial environment.")] = None,
        seeds: Annotated[Optional[int], typer.Option("--seeds", help="Independent repetitions (per initial environment).")] = None,
        initial_envs: Annotated[Optional[int], typer.Option("--initial-envs", help="Initial environments crossed with the seeds (thesis: 6 x 5 seeds); 1: each seed its own.")] = None,
        deploy: Annotated[Optional[int], typer.Option("--deploy", help="Deployment environments for evaluation.")] = None,
        particles: Particles = None,
        candidates: Candidates = None,
        jobs: Annotated[int, typer.Option("--jobs", "-j", help="Seeds run at once.")] = 1,
        executor: Annotated[str, typer.Option("--executor", help="local or ray.")] = "local",
        address: Annotated[Optional[str], typer.Option("--address", help="Ray cluster address.")] = None,
        seed: Seed = None,
        config: ConfigFile = None,
        sets: Sets = None,
        fmt: Format = "human",
    ) -> None:
        """The simulated-designer experiment of thesis §4.3: relative regret of the posterior
        mean and of the proxy per iteration on M_deploy, violation counts and the edge-case
        ratio r(M_next), for each method and mode; results.csv, summary.csv, tests.csv,
        stats.json and regret.png (the shape of Fig. 4.4). Repetitions are (initial
        environment, seed): --initial-envs 6 --seeds 5 is the thesis' 30, each initial
        environment shared by every method; tests.csv pairs them (exact one-sided sign-flip
        test, bootstrap 95% intervals, d_z). Belief and proposal settings are the `design`
        section: --set design.normalizers=32.

        Example: hrirobust ird-experiment --methods infogain,random,difficulty --mode both --iterations 9 --seeds 5 --deploy 500 --out runs/ird
        """
        from hrirobust.ird.experiment import ExperimentConfig, write_experiment

        fmt = check_format(fmt)
        install_progress(fmt)
        modes = None
        if mode is not None:
            if mode not in ("joint", "independent", "both"):
                raise UsageError(f"--mode {mode!r} is not one of joint, independent, both")
            modes = ("joint", "independent") if mode == "both" else (mode,)
        cfg = resolve_config(ExperimentConfig, config, sets or [], methods=methods, modes=modes,
                             iterations=iterations, seeds=seeds, initial_envs=initial_envs, deploy=deploy, seed=seed,
                             **{"design.particles": particles, "design.candidates": candidates})
        table, tests, seconds = write_experiment(out, cfg, executor=executor, jobs=jobs, address=address)
        if fmt == "json":
            emit({"out": str(out), "seconds": seconds, "summary": table, "tests": tests}, fmt)
        else:
            emit_rows(table, fmt, title=f"final relative regret ({out})")
            if tests:
                emit_rows(tests, fmt, title="infogain against the baselines (paired over repetitions)")

    @app.command("ird-render", rich_help_panel="Assisted reward design", short_help="Plan an environment for given weights and draw it.")
    def ird_render(
        env: Annotated[Path, typer.Option("--env", help="YAML with an 'env' mapping (a proposal.yaml or a history entry).")],
        out: OutFile,
        weights: Annotated[str, typer.Option("--weights", help="'true', or name=value pairs (speed=2.5,car=1,...); several separated by ';'.")] = "true",
        seed: Seed = None,
        fmt: Format = "human",
    ) -> None:
        """Plan the environment for the given weights and draw it top-down as a PNG.

        Example: hrirobust ird-render --env runs/next/proposal.yaml --weights 'true;speed=1,car=1,lane=3' --out env.png
        """
        from hrirobust.ird.render import load_env, parse_weight_list, render_plans

        fmt = check_format(fmt)
        e = load_env(env)
        ws, labels = parse_weight_list(weights)
        if not bool(ws.isfinite().all()):
            raise UsageError(f"--weights {weights!r}: every weight must be a finite number")
        emit({"out": str(out), **render_plans(out, e, ws, labels)}, fmt)
