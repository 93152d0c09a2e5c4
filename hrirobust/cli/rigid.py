"""`hrirobust rigid-adversary | rigid-frontier | rigid-personalize | rigid-robustify | rigid-compare`:
natural adversarial humans, the natural-adversarial frontier of a robot, and the robots of thesis
Fig. 6.10 (vanilla, Gleave et al., Robust GT; PALM's through its own verbs, whose robots
rigid-adversary and rigid-frontier take as --robot)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from hrirobust.cli.options import ConfigFile, Format, Out, OutFile, Seed, Sets
from hrirobust.cli.output import check_format, emit, install_progress
from hrirobust.core.errors import UsageError

ORDER = 47

Opt = typer.Option
Robot = Annotated[str, Opt("--robot", help="Robot policy artifact (rigid-personalize --out, or a single-agent policy), or POPULATION#member for its co-optimised robot; rigid-adversary and rigid-frontier also take a PALM robot (palm-train or palm-adapt --out), which acts on its window of each episode.", show_default=False)]
Human = Annotated[str, Opt("--human", help="Synthetic human: a policy artifact with a human agent, or POPULATION#member.", show_default=False)]
Canonical = Annotated[Path, Opt("--canonical", help="Canonical pair-trajectories artifact (pair-rollout --out: the synthetic human with the robot).", show_default=False)]
Preset = Annotated[Optional[str], Opt("--preset", help="Adversary settings: hrirobust (the defaults: 4 discriminator steps per PPO iteration, warm-up, hinge cost, exploration floor) or thesis (§6.4: one step per iteration, no warm-up, eq. 6.6 cost, no floor); --config and --set go above it.")]
Init = Annotated[Optional[str], Opt("--init", help="Warm-start the adversaries from this base adversary (a rigid-adversary --out) instead of the synthetic human.")]


def _robot_kinds() -> None:
    """Let --robot take the robots other layers define: importing `hrirobust.palm` registers the
    palm-model loader with `hrirobust.humans.partners` (rigid may not import palm; the CLI may)."""
    import hrirobust.palm  # noqa: F401


def _canonical(path: Path, robot: str | None = None, human: str | None = None):
    """The canonical data, checked against the policies' env (wrong kind or env: exit 2)."""
    from hrirobust.core.trajectories import load_pair_trajectories
    from hrirobust.humans.partners import load_partner, member_env
    from hrirobust.rigid.adversary import check_canonical

    canon = load_pair_trajectories(path, "--canonical")
    for flag, spec in (("--robot", robot), ("--human", human)):
        env = member_env(spec, flag)
        if env is not None and env[0] != canon.env_id:
            raise UsageError(f"--canonical {path} is from {canon.env_id} but {flag} {spec} lives in {env[0]}; "
                             "give a canonical dataset of that env")
    r = load_partner(robot, "robot", single_agent_ok=True) if robot else None
    h = load_partner(human, "human") if human else None
    for flag, p in (("--robot", r), ("--human", h)):
        env_id = getattr(p, "env_id", None)
        if env_id is not None and env_id != canon.env_id and "StaticHuman" not in str(env_id):
            raise UsageError(f"--canonical {path} is from {canon.env_id} but {flag} was trained on {env_id}; "
                             "give a canonical dataset of the policy's env")
    check_canonical(canon, r, h)
    return canon, r, h


def _check_lambda(lam: float) -> None:
    import math

    if not math.isfinite(lam) or lam < 0:
        raise UsageError(f"--lambda {lam} must be a finite number >= 0 (0: purely adversarial)")


def _inputs(*specs) -> list[str]:
    from hrirobust.humans.partners import parse_partner

    return sorted({parse_partner(s)[0] for s in specs if s and s != "static"})


def register(app: typer.Typer) -> None:
    @app.command("rigid-adversary", rich_help_panel="RIGID", short_help="Train one natural adversarial human against a robot.")
    def rigid_adversary(
        out: Out,
        robot: Robot,
        human: Human,
        canonical: Canonical,
        lam: Annotated[Optional[float], Opt("--lambda", help="lambda of eq. 6.10: weight of the naturalness cost (0: purely adversarial; default 1).")] = None,
        method: Annotated[Optional[str], Opt("--method", help="Naturalness measure: lsgan, kl or mmd.")] = None,
        steps: Annotated[Optional[int], Opt("--steps", help="PPO steps of the adversary.")] = None,
        init: Init = None,
        preset: Preset = None,
        seed: Seed = None,
        config: ConfigFile = None,
        sets: Sets = None,
        fmt: Format = "human",
    ) -> None:
        """Train one natural adversarial human against a frozen robot (thesis eq. 6.10): PPO on
        -R(robot, human) - lambda * D, one discriminator step between policy iterations, warm-started
        from the synthetic human. Writes a policy artifact (agent "human") with its measure and its
        naturalness / adversarialness in the metrics.

        Example: hrirobust rigid-adversary --robot runs/rigid/robot --human runs/rigid/pop#s0
        --canonical runs/rigid/canonical --lambda 0.1 --out runs/rigid/adv-0.1
        """
        from hrirobust.core.config import resolve_config
        from hrirobust.rigid.adversary import AdversaryConfig, train_adversary, write_adversary
        from hrirobust.rigid.adversary import preset as adversary_preset
        from hrirobust.rl.policies import load_policy

        fmt = check_format(fmt)
        _robot_kinds()
        cfg = resolve_config(AdversaryConfig, config, sets or [], presets=adversary_preset(preset), lam=lam, method=method, seed=seed,
                             **{"ppo.total_steps": steps})
        _check_lambda(cfg.lam)
        canon, r, h = _canonical(canonical, robot, human)
        base = load_policy(init, agent="human", what="--init") if init else None
        install_progress(fmt)
        res = train_adversary(r, h, canon, cfg, init=base)
        write_adversary(out, res, canon, cfg, meta={"robot": robot, "human": human},
                        inputs=_inputs(robot, human, canonical, init))
        emit({"out": str(out), **{k: v for k, v in res["metrics"].items() if k != "return_range"}}, fmt,
             title="rigid-adversary")

    @app.command("rigid-frontier", rich_help_panel="RIGID", short_help="Compute a robot's natural-adversarial frontier.")
    def rigid_frontier(
        out: Out,
        robot: Robot,
        human: Human,
        canonical: Canonical,
        rounds: Annotated[Optional[int], Opt("--rounds", help="Refinement rounds d of Alg. 5 (default 3).")] = None,
        per_round: Annotated[Optional[int], Opt("--per-round", help="Lambdas k per round and seed (default 6).")] = None,
        seeds: Annotated[Optional[int], Opt("--seeds", help="Independent histories (default 3).")] = None,
        steps: Annotated[Optional[int], Opt("--steps", help="PPO steps of each adversary.")] = None,
        jobs: Annotated[Optional[int], Opt("--jobs", help="Adversary runs at once.")] = None,
        executor: Annotated[Optional[str], Opt("--executor", help="local or ray.")] = None,
        address: Annotated[Optional[str], Opt("--address", help="Ray cluster address (with --executor ray).")] = None,
        batch_members: Annotated[Optional[int], Opt("--batch-members", help="Adversaries of a round trained together in one process by population-batched PPO, each the run it is alone (default: a round's runs split evenly over the --jobs workers; 1: one run per process).")] = None,
        init: Init = None,
        preset: Preset = None,
        videos: Annotated[Optional[bool], Opt("--videos/--no-videos", help="Render the Pareto points' adversaries with the robot (MP4; default on).", show_default=False)] = None,
        seed: Seed = None,
        config: ConfigFile = None,
        sets: Sets = None,
        fmt: Format = "human",
    ) -> None:
        """Compute a robot's natural-adversarial frontier (thesis Alg. 5 with LARGEST-JUMP, Alg. 6):
        rounds x per-round lambdas per seed, in log space over [1e-5, 10] then refined where
        naturalness jumps most; the Pareto set, its AUC (lower is more robust), frontier.png and
        MP4s of the Pareto points. Resumable: runs finished before a kill are not trained again.

        Example: hrirobust rigid-frontier --robot runs/rigid/robot --human runs/rigid/pop#s0
        --canonical runs/rigid/canonical --rounds 3 --per-round 6 --seeds 3 --jobs 2 --out runs/rigid/frontier
        """
        from hrirobust.core.config import resolve_config
        from hrirobust.rigid.adversary import preset as adversary_preset
        from hrirobust.rigid.frontier import FrontierConfig, check_out, run_frontier, spec_id

        fmt = check_format(fmt)
        _robot_kinds()
        chosen = adversary_preset(preset)
        cfg = resolve_config(FrontierConfig, config, sets or [], presets=None if chosen is None else {"adversary": chosen},
                             rounds=rounds, per_round=per_round, seeds=seeds,
                             jobs=jobs, executor=executor, address=address, videos=videos, seed=seed, batch_members=batch_members,
                             **{"adversary.ppo.total_steps": steps})
        _canonical(canonical, robot, human)
        check_out(out, spec_id(robot))
        if init:
            from hrirobust.rl.policies import load_policy

            load_policy(init, agent="human", what="--init")
        install_progress(fmt)
        log = None if fmt == "json" else (lambda s: typer.echo(s, err=True))
        emit(run_frontier(robot, human, str(canonical), cfg, out, init=init, log=log), fmt, title="rigid-frontier")

    @app.command("rigid-personalize", rich_help_panel="RIGID", short_help="Train a personalised robot for given humans.")
    def rigid_personalize(
        out: Out,
        human: Annotated[list[str], Opt("--human", help="Synthetic human POPULATION#member (repeat for Gleave et al.: one robot with several humans drawn per episode).", show_default=False)],
        expert: Annotated[Optional[str], Opt("--expert", help="Co-optimised expert robot for the BC loss (POPULATION#member); default: the first human's member.")] = None,
        steps: Annotated[Optional[int], Opt("--steps", help="PPO steps.")] = None,
        bc_weight: Annotated[Optional[float], Opt("--bc-weight", help="Weight of the BC loss towards the expert (thesis RL 0.1 : BC 1, i.e. 10; 0: none).")] = None,
        seed: Seed = None,
        config: ConfigFile = None,
        sets: Sets = None,
        fmt: Format = "human",
    ) -> None:
        """Train a personalised robot (thesis §6.5, vanilla RL): PPO on the task reward with BC
        towards the co-optimised expert robot, with the synthetic human of a population member;
        several --human give Gleave et al.'s robot (humans drawn per episode). Success is
        evaluated with the first human.

        Example: hrirobust rigid-personalize --human runs/rigid/pop#s0 --out runs/rigid/robot
        """
        from hrirobust.core.config import resolve_config
        from hrirobust.humans.partners import load_partner, member_humans
        from hrirobust.rigid.robustify import RobotConfig, save_robot, train_robot

        fmt = check_format(fmt)
        cfg = resolve_config(RobotConfig, config, sets or [], bc_weight=bc_weight, seed=seed,
                             **{"ppo.total_steps": steps})
        env_id, env_kwargs, humans = member_humans(human)
        ex = load_partner(expert or human[0], "robot")
        install_progress(fmt)
        res = train_robot(env_id, env_kwargs, humans, None, cfg, expert=ex)
        save_robot(out, res, env_id, env_kwargs, config={"human": human, "expert": expert or human[0],
                                                         **__import__("dataclasses").asdict(cfg)},
                   inputs=_inputs(*human, expert), meta={"method": "gleave" if len(human) > 1 else "vanilla"})
        emit({"out": str(out), "env": env_id, **res["metrics"]}, fmt, title="rigid-personalize")

    @app.command("rigid-robustify", rich_help_panel="RIGID", short_help="Retrain a robot against its frontier (Robust GT).")
    def rigid_robustify(
        out: Out,
        robot: Robot,
        frontier: Annotated[Path, Opt("--frontier", help="The robot's frontier (rigid-frontier --out).", show_default=False)],
        human: Human,
        expert: Annotated[Optional[str], Opt("--expert", help="Expert robot for the BC loss (default: the --human member's).")] = None,
        rate: Annotated[float, Opt("--rate", help="Fraction of episodes with a frontier adversary (thesis 0.15).")] = 0.15,
        count: Annotated[int, Opt("--count", help="Adversaries taken from the frontier.")] = 3,
        band: Annotated[str, Opt("--band", help="Naturalness band LO,HI of the adversaries taken (thesis 0.2,0.8).")] = "0.2,0.8",
        steps: Annotated[Optional[int], Opt("--steps", help="PPO steps of the continued training.")] = None,
        seed: Seed = None,
        config: ConfigFile = None,
        sets: Sets = None,
        fmt: Format = "human",
    ) -> None:
        """Robust GT (thesis §6.5): continue the robot's training from its policy with the frontier's
        adversaries of naturalness in [0.2, 0.8] and lowest robot reward sampled --rate of the time
        beside the original human.

        Example: hrirobust rigid-robustify --robot runs/rigid/robot --frontier runs/rigid/frontier
        --human runs/rigid/pop#s0 --rate 0.15 --out runs/rigid/robust-gt
        """
        from hrirobust.core.config import resolve_config
        from hrirobust.rigid.robustify import RobotConfig, parse_band, robust_gt, save_robot

        fmt = check_format(fmt)
        lo_hi = parse_band(band, rate, count)
        cfg = resolve_config(RobotConfig, config, sets or [], seed=seed, **{"ppo.total_steps": steps})
        install_progress(fmt)
        res, env_id, env_kwargs, picked = robust_gt(robot, frontier, human, expert, rate, count, lo_hi, cfg)
        save_robot(out, res, env_id, env_kwargs,
                   config={"robot": robot, "frontier": str(frontier), "human": human, "rate": rate,
                           "picked": [r["name"] for r in picked], **__import__("dataclasses").asdict(cfg)},
                   inputs=_inputs(robot, human, frontier, expert), meta={"method": "robust-gt"})
        emit({"out": str(out), "adversaries": len(picked), **res["metrics"]}, fmt, title="rigid-robustify")

    @app.command("rigid-compare", rich_help_panel="RIGID", short_help="Tabulate and overlay frontiers (thesis Fig. 6.10).")
    def rigid_compare(
        out: OutFile,
        frontier: Annotated[list[str], Opt("--frontier", help="NAME=FRONTIER_DIR (repeat): one per method; the robot's success is read from the frontier's robot artifact. A NAME given again, or a DIR that is a quoted glob ('vanilla=runs/r*/frontier-vanilla', matches in natural order), adds replicates: independent runs of the chain, replicate i of every method sharing its pair; rows are then mean ± std over replicates and orderings paired tests.", show_default=False)],
        success: Annotated[Optional[list[str]], Opt("--success", help="NAME=VALUE: the success of a method whose robot artifact does not record it (e.g. PALM's).")] = None,
        fmt: Format = "human",
    ) -> None:
        """The table of thesis Fig. 6.10 (AUC and success per method, beside the thesis' numbers)
        as Markdown at --out, and the overlaid frontiers as a PNG beside it (same name, .png).

        Example: hrirobust rigid-compare --frontier vanilla=runs/rigid/frontier-vanilla
        --frontier robust-gt=runs/rigid/frontier-robust-gt --out runs/rigid/table.md
        """
        from hrirobust.rigid.compare import compare, expand_replicates

        fmt = check_format(fmt)
        if out.suffix.lower() != ".md":
            raise UsageError(f"--out {out}: give a .md file name (the PNG is written beside it)")
        pairs: dict[str, list[Path]] = {}
        for item in frontier:
            name, sep, path = item.partition("=")
            if not sep or not name or not path:
                raise UsageError(f"--frontier {item!r}: give NAME=FRONTIER_DIR")
            pairs.setdefault(name, []).extend(expand_replicates(path, f"--frontier {item}"))
        given = {}
        for item in success or []:
            name, sep, v = item.partition("=")
            try:
                given[name] = float(v)
            except ValueError as e:
                raise UsageError(f"--success {item!r}: give NAME=NUMBER") from e
            if not sep or not 0 <= given[name] <= 1:
                raise UsageError(f"--success {item!r}: give NAME=NUMBER with the number in [0, 1]")
        emit(compare(pairs, out, given), fmt, title="rigid-compare")
