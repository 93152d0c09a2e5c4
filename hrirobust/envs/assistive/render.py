"""Offscreen video of one episode of a two-agent task.

MuJoCo renders offscreen through the GL backend named by `MUJOCO_GL`, which it reads when it is
first imported; `hrirobust.envs` sets it to `egl` unless it is set (osmesa: software).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from hrirobust.core.errors import UsageError


def _check_writer(path: Path) -> None:
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise UsageError(f"--out {path}: give a .mp4 or .gif file name")
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401  (a dependency; a broken install still gets a clear error)
        except ImportError as e:
            raise UsageError(f"--out {path}: writing .mp4 needs the imageio-ffmpeg package, which is not "
                             "installed; reinstall hrirobust or give a .gif file name") from e


def render_episode(env_id: str, robot, human, path: str | os.PathLike, seed: int = 0, steps: int | None = None,
                   width: int = 480, height: int = 360, fps: int = 10, env_kwargs: dict | None = None) -> dict:
    """Roll one episode with `robot` and `human` policies (None: the agent holds its start
    posture) and write it.

    Returns {frames, return, success}.
    """
    from hrirobust.core.artifacts import atomic_path
    from hrirobust.envs.assistive import TWO_AGENT, make_vec
    from hrirobust.envs.assistive.wrappers import observe_step, partner_session

    path = Path(path)
    _check_writer(path)
    if env_id not in TWO_AGENT:
        raise UsageError(f"--env {env_id!r}: render takes a two-agent env, one of {', '.join(TWO_AGENT)}")
    env = make_vec(env_id, 1, autoreset=False, **(env_kwargs or {}))
    for agent, policy in (("robot", robot), ("human", human)):
        if policy is None:
            env.unwrapped.hold_still(agent)
    obs, _ = env.reset(seed=seed)
    base = env.unwrapped if hasattr(env, "unwrapped") else env
    actors = {"robot": partner_session(robot, base), "human": partner_session(human, base)}
    try:
        first = env.render_frame(0, width, height)
    except Exception as e:  # no GL context: name the variable that picks the backend
        raise UsageError(f"offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} ({e}); "
                         "set MUJOCO_GL=egl (GPU/EGL) or MUJOCO_GL=osmesa (software) and retry") from e
    frames, total, info = [first], 0.0, {}
    for _ in range(int(steps or env.max_episode_steps)):
        act = {a: (np.zeros((1, env.act_dims[a])) if p is None else p.act(obs[a])) for a, p in actors.items()}
        obs, rew, term, trunc, info = env.step(act)
        for actor in actors.values():  # stateful partners (a PALM robot's window) see the step
            observe_step(actor, act, info, np.asarray(term) | np.asarray(trunc))
        total += float(rew[0])
        frames.append(env.render_frame(0, width, height))
    env.close()
    with atomic_path(path) as tmp:
        if path.suffix.lower() == ".mp4":
            import imageio.v2 as imageio

            imageio.mimwrite(tmp, frames, fps=fps)
        else:
            from PIL import Image

            imgs = [Image.fromarray(f) for f in frames]
            imgs[0].save(tmp, save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)
    return {"out": str(path), "frames": len(frames), "return": round(total, 3),
            "success": bool(info.get("success", np.zeros(1))[0])}
