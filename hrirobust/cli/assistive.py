"""`hrirobust human-cooptimize`, `render` and `pair-rollout`: assistive-task populations, videos and
two-agent trajectories."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from hrirobust.cli.options import ConfigFile, Format, Out, OutFile, Seed, Sets
from hrirobust.cli.output import check_format, console, emit, install_progress

ORDER = 40

Opt = typer.Option


def _policy(spec: Optional[str], agent: str, single_agent_ok: bool = False):
    import hrirobust.palm  # noqa: F401  (registers the palm-model partner loader: a PALM robot rolls out too)
    from hrirobust.humans.partners import load_partner

    return load_partner(spec, agent, single_agent_ok)


def register(app: typer.Typer) -> None:
    @app.command("human-cooptimize", rich_help_panel="Simulated humans", short_help="Co-train a human and a robot per population member.")
    def human_cooptimize(
        out: Out,
        population: Annotated[Optional[Path], Opt("--population", help="Population spec YAML (members, penalties, itch regions, seeds).")] = None,
        env: Annotated[Optional[str], Opt("--env", help="Two-agent env id (default: the spec's env).")] = None,
        steps: Annotated[Optional[int], Opt("--steps", help="PPO steps per member.")] = None,
        num_envs: Annotated[Optional[int], Opt("--num-envs", help="Parallel envs per member (default 8).")] = None,
        eval_episodes: Annotated[Optional[int], Opt("--eval-episodes", help="Evaluation episodes per member (default 16).")] = None,
        executor: Annotated[Optional[str], Opt("--executor", help="local or ray.")] = None,
        jobs: Annotated[Optional[int], Opt("--jobs", help="Members trained at once.")] = None,
        address: Annotated[Optional[str], Opt("--address", help="Ray cluster address (with --executor ray).")] = None,
        batch_members: Annotated[Optional[int], Opt("--batch-members", help="Members trained together in one process by population-batched PPO, the same results at a fraction of the cost (default: the members split evenly over the --jobs workers; 1: one member per process).")] = None,
        base_steps: Annotated[Optional[int], Opt("--base-steps", help="Train a shared base pair for this many steps first and warm-start every member from it (--steps is then each member's fine-tuning budget).")] = None,
        min_success: Annotated[Optional[float], Opt("--min-success", help="Retrain members whose success (mean actions) is below this; fail if they stay below.")] = None,
        retries: Annotated[Optional[int], Opt("--retries", help="Retraining attempts per member below --min-success (default 2).")] = None,
        expert: Annotated[Optional[str], Opt("--expert", help="Each member's expert robot: cooptimized (default), scripted (the task's privileged controller; trains nothing), or best (the better of the two per member).")] = None,
        seed: Seed = None,
        config: ConfigFile = None,
        sets: Sets = None,
        fmt: Format = "human",
    ) -> None:
        """Co-train a human and a robot PPO policy per population member on the shared reward
        plus the human action penalty c_p (thesis eq. 5.3), and write a population artifact with
        each member's human, its co-optimised expert robot, its parameters and named splits.

        Example: hrirobust human-cooptimize --env hrirobust/ItchScratching-v0
        --population pop.yaml --steps 200000 --jobs 2 --out runs/itch-pop
        """
        from hrirobust.core.config import resolve_config
        from hrirobust.humans.cooptimize import CooptimizeConfig, cooptimize

        fmt = check_format(fmt)
        install_progress(fmt)
        cfg = resolve_config(CooptimizeConfig, config, sets or [], env=env,
                             population=None if population is None else str(population),
                             eval_episodes=eval_episodes, **{"ppo.total_steps": steps, "ppo.num_envs": num_envs}, executor=executor, jobs=jobs,
                             address=address, seed=seed, min_success=min_success, retries=retries, base_steps=base_steps,
                             batch_members=batch_members, expert=expert)
        if cfg.expert == "scripted" and cfg.base_steps:
            console(stderr=True).print("human-cooptimize: --expert scripted trains nothing (the task's human is "
                                       "scripted), so --base-steps and --steps go unused", markup=False)
        emit(cooptimize(cfg, out), fmt, title="human-cooptimize")

    @app.command("render", rich_help_panel="Simulated humans", short_help="Render one episode offscreen to a .gif or .mp4.")
    def render(
        out: OutFile,
        env: Annotated[str, Opt("--env", help="Two-agent env id.")] = "hrirobust/ItchScratching-v0",
        robot: Annotated[Optional[str], Opt("--robot", help="Robot policy artifact, POPULATION#member, or static.")] = None,
        human: Annotated[Optional[str], Opt("--human", help="Human policy artifact, POPULATION#member, or static.")] = None,
        steps: Annotated[Optional[int], Opt("--steps", help="Steps to render (default: the episode length).")] = None,
        width: Annotated[int, Opt("--width", help="Frame width in pixels.")] = 480,
        height: Annotated[int, Opt("--height", help="Frame height in pixels.")] = 360,
        seed: Seed = None,
        fmt: Format = "human",
    ) -> None:
        """Render one episode offscreen (MUJOCO_GL=egl, or osmesa) to a .gif, or to an .mp4 when
        imageio-ffmpeg is installed. A missing policy stays still (static).

        Example: hrirobust render --env hrirobust/ItchScratching-v0
        --robot runs/itch-pop#q1-0-cp3-s0 --human runs/itch-pop#q1-0-cp3-s0 --out itch.gif
        """
        from hrirobust.core.errors import UsageError
        from hrirobust.envs.assistive.render import render_episode

        fmt = check_format(fmt)
        if width < 16 or height < 16:
            raise UsageError(f"--width {width} / --height {height}: frames need at least 16 pixels a side")
        from hrirobust.humans.partners import recorded_env

        r, h = _policy(robot, "robot"), _policy(human, "human")
        # a population member is a person: render it in its own env (hidden parameters, c_p, length);
        # so is a policy trained in a non-default env (a RIGID adversary or robot)
        member = recorded_env(human) or recorded_env(robot)
        env_kwargs = None
        if member is not None:
            if member[0] != env:
                raise UsageError(f"--env {env}: the member given lives in {member[0]}; pass --env {member[0]}")
            env_kwargs = member[1]
        emit(render_episode(env, r, h, out, seed=seed or 0, steps=steps, width=width, height=height,
                            env_kwargs=env_kwargs), fmt, title="render")

    @app.command("pair-rollout", rich_help_panel="Simulated humans", short_help="Roll a robot and a human out together.")
    def pair_rollout(
        out: Out,
        robot: Annotated[str, Opt("--robot", help="Robot policy artifact, POPULATION#member (its co-optimised robot), a palm-train artifact, or static.", show_default=False)],
        human: Annotated[str, Opt("--human", help="Human policy artifact, POPULATION#member, or static.", show_default=False)],
        env: Annotated[Optional[str], Opt("--env", help="Two-agent env id (default: the member's env, else the robot policy's).")] = None,
        episodes: Annotated[int, Opt("--episodes", "-n", help="Number of episodes.")] = 40,
        steps: Annotated[Optional[int], Opt("--steps", help="Steps per episode (default: the member's, else the env's episode length).")] = None,
        deterministic: Annotated[bool, Opt("--deterministic/--sample", help="The policies' mean actions, or sampled ones.")] = True,
        seed: Seed = None,
        fmt: Format = "human",
    ) -> None:
        """Roll a robot and a human policy out together in a two-agent task and write a
        "pair-trajectories" artifact: both agents' observations and actions, contact forces,
        features, the true reward and its terms, success and each episode's hidden parameters.
        A population member's own env (hidden parameters, c_p, episode length) is restored;
        40 x 100 steps of a member's human with its robot is RIGID's canonical dataset.

        Example: hrirobust pair-rollout --robot runs/itch-pop#q1-0-cp3-s0
        --human runs/itch-pop#q1-0-cp3-s0 --episodes 40 --steps 100 --out runs/canonical
        """
        import numpy as np

        from hrirobust.core.errors import UsageError
        from hrirobust.core.trajectories import save_pair_trajectories
        from hrirobust.envs.assistive import TWO_AGENT
        from hrirobust.humans.partners import parse_partner, recorded_env
        from hrirobust.rl.pair_rollout import pair_rollout as roll

        fmt = check_format(fmt)
        if episodes < 1:
            raise UsageError(f"--episodes {episodes} must be at least 1")
        if steps is not None and steps < 1:
            raise UsageError(f"--steps {steps} must be at least 1")
        specs = {"robot": robot, "human": human}
        policies = {a: _policy(s, a, single_agent_ok=True) for a, s in specs.items()}
        # a member is a person: the human's env wins, a robot member must come from the same env
        # (or an artifact trained in a non-default env, e.g. a RIGID adversary or robot)
        members = {a: recorded_env(s) for a, s in specs.items()}
        member = members["human"] or members["robot"]
        env_kwargs: dict = {}
        if member is not None:
            for a, m in members.items():
                if m is not None and m[0] != member[0]:
                    raise UsageError(f"--{a} {specs[a]}: that member lives in {m[0]}, the other agent's in {member[0]}")
            if env is not None and env != member[0]:
                raise UsageError(f"--env {env}: the member given lives in {member[0]}; pass --env {member[0]} or leave it out")
            env, env_kwargs = member[0], dict(member[1])
        elif env is None:
            env = getattr(policies["robot"], "env_id", None)
            if env not in TWO_AGENT:
                raise UsageError(f"--env: give the two-agent env ({', '.join(TWO_AGENT)}); "
                                 "it cannot be told from --robot and --human")
        trajs = roll(env, policies["robot"], policies["human"], episodes, np.random.default_rng(seed or 0),
                     env_kwargs=env_kwargs, max_steps=steps, deterministic=deterministic)
        ret = trajs.returns
        metrics = {"episodes": len(trajs), "steps": int(trajs.rewards.shape[1]),
                   "true_return_mean": round(float(ret.mean()), 4), "true_return_std": round(float(ret.std()), 4),
                   "success_rate": round(float(trajs.success.mean()), 4),
                   **{f"max_{k}": round(float((v * trajs.mask).max()), 4) for k, v in trajs.forces.items()}}
        inputs = sorted({parse_partner(s)[0] for s in specs.values() if s != "static"})
        save_pair_trajectories(out, trajs, config={"env": env, "env_kwargs": trajs.env_kwargs, **specs,
                                                   "episodes": episodes, "steps": steps,
                                                   "deterministic": deterministic, "seed": seed},
                               inputs=inputs, metrics=metrics)
        emit({"out": str(out), "env": env, **metrics}, fmt, title="pair-rollout")
