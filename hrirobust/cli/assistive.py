"""`hrirobust human-cooptimize` and `hrirobust render`: assistive-task populations and videos."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from hrirobust.cli.options import ConfigFile, Format, Out, OutFile, Seed, Sets
from hrirobust.cli.output import check_format, emit, install_progress

ORDER = 40

Opt = typer.Option


def _policy(spec: Optional[str], agent: str):
    from hrirobust.humans.partners import load_partner

    return load_partner(spec, agent)


def register(app: typer.Typer) -> None:
    @app.command("human-cooptimize")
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
        min_success: Annotated[Optional[float], Opt("--min-success", help="Retrain members whose success (mean actions) is below this; fail if they stay below.")] = None,
        retries: Annotated[Optional[int], Opt("--retries", help="Retraining attempts per member below --min-success (default 2).")] = None,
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
        from hrirobust.humans.population import CooptimizeConfig, cooptimize

        fmt = check_format(fmt)
        install_progress(fmt)
        cfg = resolve_config(CooptimizeConfig, config, sets or [], env=env,
                             population=None if population is None else str(population),
                             eval_episodes=eval_episodes, **{"ppo.total_steps": steps, "ppo.num_envs": num_envs}, executor=executor, jobs=jobs,
                             address=address, seed=seed, min_success=min_success, retries=retries)
        emit(cooptimize(cfg, out), fmt, title="human-cooptimize")

    @app.command("render")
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
        from hrirobust.humans.partners import member_env

        r, h = _policy(robot, "robot"), _policy(human, "human")
        # a population member is a person: render it in its own env (hidden parameters, c_p, length)
        member = member_env(human) or member_env(robot)
        env_kwargs = None
        if member is not None:
            if member[0] != env:
                raise UsageError(f"--env {env}: the member given lives in {member[0]}; pass --env {member[0]}")
            env_kwargs = member[1]
        emit(render_episode(env, r, h, out, seed=seed or 0, steps=steps, width=width, height=height,
                            env_kwargs=env_kwargs), fmt, title="render")
