"""`hrirobust ird-propose | ird-experiment | ird-render`: assisted reward design (thesis ch. 4)."""

from __future__ import annotations

import shutil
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


def _design_config(config, sets, particles, candidates):
    from hrirobust.ird.experiment import DesignConfig

    cfg = resolve_config(DesignConfig, config, sets or [], particles=particles, candidates=candidates)
    if cfg.particles < 2 or cfg.candidates < 1 or cfg.normalizers < 1:
        raise UsageError("--particles must be at least 2, --candidates and normalizers at least 1")
    return cfg


def _check_method(method: str) -> str:
    from hrirobust.ird.acquisition import METHODS

    if method not in METHODS:
        raise UsageError(f"--method {method!r} is not one of {', '.join(METHODS)}")
    return method


def _write_proposal(out: Path, history, proposal, method: str, cfg, extra_meta: dict | None = None) -> None:
    import torch
    import yaml

    from hrirobust.core.artifacts import write_artifact
    from hrirobust.envs.driving.render import render_png
    from hrirobust.ird.experiment import weights_tensor
    from hrirobust.ird.history import env_to_dict, history_to_yaml
    from hrirobust.ird.planner import plan_batch

    plan = plan_batch(weights_tensor(proposal.map_weights), proposal.env[None], cfg.planner())
    entry = {"env": env_to_dict(proposal.env),
             "weights": {k: round(v, 4) for k, v in proposal.map_weights.items()}}
    with write_artifact(out, "ird-proposal", 1, config=cfg) as w:
        w.save_text("# The proposed environment. Edit the weights (they start at the robot's MAP\n"
                    "# estimate) and append this entry to the 'designs' list of your history.\n"
                    + yaml.safe_dump([entry], sort_keys=False, default_flow_style=None), "proposal.yaml")
        w.save_text(history_to_yaml(history), "history.yaml")
        render_png(w.file("proposal.png"), proposal.env, [plan.states[0]], ["MAP plan"],
                   title=f"{method} proposal")
        w.save_json(proposal.belief.summary(), "posterior.json")
        rows = [{"score": float(s), **{f"{k}_{a}": v for k, xy in env_to_dict(c).items() for a, v in zip("xy", xy)}}
                for c, s in zip(proposal.candidates, proposal.scores)]
        w.save_csv(rows, "scores.csv")
        w.meta.update({"method": method, "mode": history.mode, "designs": len(history.designs),
                       "env": env_to_dict(proposal.env), "map": proposal.map_weights,
                       "best_score": float(torch.max(proposal.scores)), **(extra_meta or {})})


def register(app: typer.Typer) -> None:
    @app.command("ird-propose")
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

        from hrirobust.ird.designer import DesignQuery, TerminalDesigner
        from hrirobust.ird.experiment import propose
        from hrirobust.ird.history import Design, load_history
        from hrirobust.ird.planner import FeatureSumCache

        fmt = check_format(fmt)
        install_progress(fmt)
        method = _check_method(method or "infogain")
        cfg = _design_config(config, sets, particles, candidates)
        hist = load_history(history)
        rng = np.random.default_rng(seed if seed is not None else 0)
        cache = FeatureSumCache(cfg.planner())
        if not interactive:
            t0 = time.perf_counter()
            prop = propose(hist, method, cfg, rng, cache)
            seconds = time.perf_counter() - t0
            _write_proposal(out, hist, prop, method, cfg, {"seconds": seconds})
            emit({"out": str(out), "method": method, "designs": len(hist.designs),
                  "best_score": float(prop.scores.max()), "seconds": round(seconds, 2),
                  **{f"map_{k}": round(v, 3) for k, v in prop.map_weights.items()}}, fmt)
            return
        designer = TerminalDesigner(sys.stdin, sys.stderr if fmt == "json" else sys.stdout)
        for _ in range(max(1, rounds)):
            prop = propose(hist, method, cfg, rng, cache)
            _write_proposal(out, hist, prop, method, cfg)
            envs = hist.with_design(Design(prop.env, {})).envs
            query = DesignQuery(envs if hist.mode == "joint" else envs[-1:],
                                tuple(prop.belief.space.names), prop.map_weights, out / "proposal.png")
            answer = designer.respond(query)
            if answer is None:
                break
            hist = hist.with_design(Design(prop.env, answer))
            from hrirobust.core.artifacts import atomic_file
            from hrirobust.ird.history import history_to_yaml

            with atomic_file(out.parent / f"{out.name}.history.yaml") as f:
                f.write(history_to_yaml(hist))
        emit({"out": str(out), "designs": len(hist.designs),
              "history": str(out.parent / f"{out.name}.history.yaml")}, fmt)

    @app.command("ird-experiment")
    def ird_experiment(
        out: Out,
        methods: Annotated[Optional[str], typer.Option("--methods", help="Comma-separated: infogain,random,difficulty.")] = None,
        mode: Annotated[Optional[str], typer.Option("--mode", help="joint, independent or both.")] = None,
        iterations: Annotated[Optional[int], typer.Option("--iterations", help="Proposals after the initial environment.")] = None,
        seeds: Annotated[Optional[int], typer.Option("--seeds", help="Independent repetitions.")] = None,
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
        ratio r(M_next), for each method and mode; results.csv, summary.csv, tests.csv and
        regret.png (the shape of Fig. 4.4).

        Example: hrirobust ird-experiment --methods infogain,random,difficulty --mode both --iterations 9 --seeds 5 --deploy 500 --out runs/ird
        """
        import dataclasses
        import time

        from hrirobust.core.artifacts import write_artifact
        from hrirobust.ird.experiment import (
            ExperimentConfig,
            run_experiment,
            summarise,
            summary_markdown,
        )
        from hrirobust.ird.plots import plot_experiment

        fmt = check_format(fmt)
        install_progress(fmt)
        modes = None
        if mode is not None:
            if mode not in ("joint", "independent", "both"):
                raise UsageError(f"--mode {mode!r} is not one of joint, independent, both")
            modes = ("joint", "independent") if mode == "both" else (mode,)
        design_sets = [x.split(".", 1)[1] for x in sets or [] if x.startswith("design.")]
        sets = [x for x in sets or [] if not x.startswith("design.")]
        try:
            cfg = resolve_config(ExperimentConfig, config, sets, methods=methods, modes=modes,
                                 iterations=iterations, seeds=seeds, deploy=deploy, seed=seed)
        except ValueError as e:
            raise UsageError(f"--methods/--mode: {e}") from e
        cfg = dataclasses.replace(cfg, design=_design_config(None, design_sets, particles, candidates))
        if cfg.iterations < 0 or cfg.seeds < 1 or cfg.deploy < 1:
            raise UsageError("--iterations must be >= 0, --seeds and --deploy >= 1")
        partial = out.parent / f".{out.name}.partial"
        partial.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        rows = run_experiment(cfg, executor=executor, jobs=jobs, address=address, partial=str(partial))
        seconds = time.perf_counter() - t0
        table, tests = summarise(rows)
        with write_artifact(out, "ird-experiment", 1, config=cfg) as w:
            w.save_csv(rows, "results.csv")
            w.save_csv(table, "summary.csv")
            if tests:
                w.save_csv(tests, "tests.csv")
            w.save_text(summary_markdown(table, tests), "summary.md")
            plot_experiment(rows, w.file("regret.png"))
            w.metrics.update({"seconds": seconds, "runs": len({(r['mode'], r['method'], r['seed']) for r in rows})})
        shutil.rmtree(partial, ignore_errors=True)
        if fmt == "json":
            emit({"out": str(out), "seconds": seconds, "summary": table, "tests": tests}, fmt)
        else:
            emit_rows(table, fmt, title=f"final relative regret ({out})")
            if tests:
                emit_rows(tests, fmt, title="infogain against the baselines (paired over seeds)")

    @app.command("ird-render")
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
        import yaml

        from hrirobust.envs.driving import core
        from hrirobust.envs.driving.render import render_png
        from hrirobust.ird.designer import parse_weights
        from hrirobust.ird.experiment import weights_tensor
        from hrirobust.ird.history import env_from_dict
        from hrirobust.ird.planner import plan_batch

        fmt = check_format(fmt)
        if not env.is_file():
            raise UsageError(f"--env {env} does not exist")
        try:
            data = yaml.safe_load(env.read_text(encoding="utf-8"))
        except yaml.YAMLError as e:
            raise UsageError(f"--env {env}: invalid YAML ({e})") from e
        if isinstance(data, list) and data:
            data = data[-1]
        if isinstance(data, dict) and "designs" in data and data["designs"]:
            data = data["designs"][-1]
        if not isinstance(data, dict) or "env" not in data:
            raise UsageError(f"--env {env}: expected a mapping with an 'env' entry (car0, car1, cone0, cone1)")
        e = env_from_dict(data["env"], f"--env {env}")
        ws, labels = [], []
        for part in [p for p in weights.split(";") if p.strip()]:
            if part.strip() == "true":
                ws.append(core.true_weights())
                labels.append("true w*")
                continue
            try:
                wd = parse_weights(part, ("car",), default={"car": 1.0})
            except ValueError as err:
                raise UsageError(f"--weights {part!r}: {err}") from err
            ws.append(weights_tensor(wd))
            labels.append(part.strip()[:40])
        if not ws:
            raise UsageError("--weights is empty; give 'true' or name=value pairs")
        import torch

        plan = plan_batch(torch.stack(ws), e[None].repeat(len(ws), 1))
        render_png(out, e, list(plan.states), labels)
        rewards = (plan.feature_sums * core.true_weights()).sum(1)
        emit({"out": str(out), **{f"true_reward[{lab}]": round(float(r), 3) for lab, r in zip(labels, rewards)},
              **{f"violations[{lab}]": int(v) for lab, v in zip(labels, plan.violations().sum((1, 2)))}}, fmt)
