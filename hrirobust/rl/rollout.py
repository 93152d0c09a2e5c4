"""Rollouts of a policy into `Trajectories`, epsilon-greedy noise, evaluation and video.

`rollout` runs `n_episodes` on a vector env. Episodes are assigned to env slots up front (slot i
runs episodes i, i + N, ...), so which episodes are kept does not depend on how long they last
(taking the first n to finish would favour short, often failed, episodes).
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np

from hrirobust.core.device import torch_threads
from hrirobust.core.errors import UsageError
from hrirobust.core.rewards import RewardFn
from hrirobust.core.trajectories import Trajectories
from hrirobust.rl.policies import Policy
from hrirobust.rl.vec import make_vec_env, real_next_obs


def random_actions(space, n: int, rng: np.random.Generator) -> np.ndarray:
    """`n` uniformly random actions of a single-env Box or Discrete space."""
    import gymnasium as gym

    if isinstance(space, gym.spaces.Discrete):
        return rng.integers(0, space.n, n).astype(np.int64) + int(space.start)
    return rng.uniform(space.low, space.high, (n, *space.shape)).astype(np.float32)


def rollout(policy: Policy, env_id: str, n_episodes: int, rng: np.random.Generator,
            epsilon: float = 0.0, max_steps: int | None = None, deterministic: bool = True,
            num_envs: int = 16) -> Trajectories:
    """Roll `policy` out for `n_episodes` episodes of `env_id`.

    Args:
        policy: the acting policy (`load_policy`).
        env_id: a registered env id.
        n_episodes: number of episodes to return.
        rng: all randomness (env seeds, policy noise, epsilon draws) comes from it.
        epsilon: per step, with this probability take a uniformly random action instead.
        max_steps: cut episodes at this many steps (default: the env's time limit).
        deterministic: the policy's mean / most likely action (True) or a sample.
        num_envs: vector env width (at most n_episodes).
    """
    if n_episodes < 1:
        raise UsageError(f"--episodes {n_episodes} must be at least 1")
    if not 0.0 <= epsilon <= 1.0:
        raise UsageError(f"--epsilon {epsilon} must be in [0, 1]")
    n_env = max(1, min(int(num_envs), n_episodes))
    env = make_vec_env(env_id, n_env, max_steps)
    try:
        with torch_threads(1):
            return rollout_env(policy, env, n_episodes, rng, epsilon, deterministic, env_id)
    finally:
        env.close()


def rollout_env(policy, env, n_episodes: int, rng: np.random.Generator, epsilon: float = 0.0,
                deterministic: bool = True, env_id: str | None = None) -> Trajectories:
    """`rollout` on a vector env that already exists (`make_vec_env`, or one following its contract,
    such as the unregistered toy envs of `hrirobust.rl.toy`); `env_id` (default `env.env_id`,
    else "") is recorded in the trajectories. Slot i of the env runs episodes i, i + N, ..."""
    env_id = env_id if env_id is not None else getattr(env, "env_id", "")
    n_env = env.num_envs
    quota = np.array([n_episodes // n_env + (i < n_episodes % n_env) for i in range(n_env)])
    done_count = np.zeros(n_env, dtype=np.int64)
    start = np.zeros(n_env, dtype=np.int64)
    episodes: list[tuple[int, int, int, int, bool | None]] = []  # (order, slot, start, end, success)
    steps: dict[str, list[np.ndarray]] = {k: [] for k in ("obs", "act", "next", "feat", "rew")}
    obs, _ = env.reset(seed=int(rng.integers(2**31)))
    t = 0
    while (done_count < quota).any():
        act = policy.act(obs, deterministic=deterministic, rng=rng)
        if epsilon > 0:
            noisy = rng.random(n_env) < epsilon
            if noisy.any():
                act = np.array(act, copy=True)
                act[noisy] = random_actions(env.single_action_space, n_env, rng)[noisy]
        next_obs, rew, term, trunc, info = env.step(act)
        done = term | trunc
        feat = info.get("features")
        steps["obs"].append(obs)
        steps["act"].append(act.reshape(n_env, -1))
        steps["next"].append(real_next_obs(next_obs, done, info))
        steps["feat"].append(np.zeros((n_env, 0), np.float32) if feat is None else feat)
        steps["rew"].append(rew)
        for i in np.flatnonzero(done):
            if done_count[i] < quota[i]:
                succ = bool(info["success"][i]) if "success" in info else None
                episodes.append((i + n_env * done_count[i], i, start[i], t + 1, succ))
                done_count[i] += 1
            start[i] = t + 1
        obs = next_obs
        t += 1
    arr = {k: np.stack(v, axis=1) for k, v in steps.items()}  # (n_env, T_total, ...)
    episodes.sort()
    horizon = max(e - s for _, _, s, e, _ in episodes)
    n = len(episodes)

    def gather(a: np.ndarray) -> np.ndarray:
        out = np.zeros((n, horizon, *a.shape[2:]), dtype=a.dtype)
        for j, (_, i, s, e, _) in enumerate(episodes):
            out[j, : e - s] = a[i, s:e]
        return out

    names = tuple(env.feature_names or ())
    tags = tuple(env.feature_tags or ())
    succ = [e[4] for e in episodes]
    return Trajectories(
        obs=gather(arr["obs"]).astype(np.float32), actions=gather(arr["act"]),
        next_obs=gather(arr["next"]).astype(np.float32), features=gather(arr["feat"]).astype(np.float32),
        rewards=gather(arr["rew"]).astype(np.float64),
        lengths=np.array([e - s for _, _, s, e, _ in episodes], dtype=np.int64),
        feature_names=names, feature_tags=tags, env_id=env_id,
        success=None if any(s is None for s in succ) else np.array(succ, dtype=bool),
        epsilon=np.full(n, float(epsilon)),
    )


def learned_returns(trajs: Trajectories, reward_fn: RewardFn) -> np.ndarray:
    """(n,) return of each episode under `reward_fn(obs, action, next_obs, features)`."""
    m = trajs.mask
    r = np.asarray(reward_fn(trajs.obs[m], trajs.actions[m].astype(np.float32), trajs.next_obs[m], trajs.features[m]),
                   dtype=np.float64).reshape(-1)
    out = np.zeros(m.shape)
    out[m] = r
    return out.sum(1)


def evaluate(policy: Policy, env_id: str, n_episodes: int, rng: np.random.Generator,
             reward_fn: RewardFn | None = None, deterministic: bool = True,
             max_steps: int | None = None) -> dict[str, float]:
    """Mean/std of true return, success rate and (with `reward_fn`) learned return."""
    trajs = rollout(policy, env_id, n_episodes, rng, max_steps=max_steps, deterministic=deterministic)
    ret = trajs.returns
    out = {"episodes": len(trajs), "true_return_mean": float(ret.mean()), "true_return_std": float(ret.std()),
           "mean_length": float(trajs.lengths.mean())}
    if trajs.success is not None:
        out["success_rate"] = float(trajs.success.mean())
    if reward_fn is not None:
        lr = learned_returns(trajs, reward_fn)
        out["learned_return_mean"] = float(lr.mean())
        out["learned_return_std"] = float(lr.std())
    return out


def _even(frame: np.ndarray) -> np.ndarray:
    """Pad a (H, W, 3) frame to even height and width (H.264 with yuv420p needs both even)."""
    f = np.asarray(frame, dtype=np.uint8)
    if f.ndim == 2:
        f = np.repeat(f[..., None], 3, axis=2)
    f = f[..., :3]
    h, w = f.shape[:2]
    if h % 2 or w % 2:
        f = np.pad(f, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
    return f


def write_video(path: str | os.PathLike, frames, fps: int = 25) -> int:
    """Write RGB frames (H, W, 3) uint8 to `path` atomically: .mp4 (H.264 through imageio-ffmpeg's
    bundled ffmpeg) or .gif (Pillow). Returns the number of frames written."""
    from hrirobust.core.artifacts import atomic_path

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise UsageError(f"--video {path}: give a .mp4 or .gif file name")
    frames = [_even(f) for f in frames]
    if not frames:
        raise ValueError("write_video: no frames")
    if len({f.shape for f in frames}) != 1:
        raise ValueError("write_video: frames differ in size")
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg
        except ImportError as e:
            raise UsageError(f"--video {path}: writing .mp4 needs the imageio-ffmpeg package, which is not "
                             "installed; install it or give a .gif file name") from e
    with atomic_path(path) as tmp:
        if suffix == ".mp4":
            h, w = frames[0].shape[:2]
            # macro_block_size=1: frames are already even-sized, so ffmpeg must not rescale them
            writer = imageio_ffmpeg.write_frames(str(tmp), (w, h), fps=fps, codec="libx264",
                                                 pix_fmt_out="yuv420p", quality=7, macro_block_size=1,
                                                 ffmpeg_log_level="error")
            writer.send(None)  # start ffmpeg
            try:
                for f in frames:
                    writer.send(np.ascontiguousarray(f))
            finally:
                writer.close()
        else:
            from PIL import Image

            imgs = [Image.fromarray(f) for f in frames]
            imgs[0].save(tmp, save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)
    return len(frames)


def render_episode(policy: Policy, env_id: str, path: str | os.PathLike, rng: np.random.Generator,
                   deterministic: bool = True, fps: int = 25) -> int:
    """Render one episode to `path` (.mp4 or .gif, see `write_video`); returns the frame count.

    MuJoCo envs render offscreen through EGL (`MUJOCO_GL=egl` unless the variable is set);
    a failing GL backend is a one-line UsageError naming MUJOCO_GL.
    """
    from hrirobust.envs import make

    path = Path(path)
    if path.suffix.lower() not in (".mp4", ".gif"):
        raise UsageError(f"--video {path}: give a .mp4 or .gif file name")
    os.environ.setdefault("MUJOCO_GL", "egl")
    env = make(env_id, render_mode="rgb_array")
    frames = []
    try:
        with torch_threads(1):
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            frames.append(_render(env, path))
            while True:
                a = policy.act(np.asarray(obs)[None], deterministic=deterministic, rng=rng)[0]
                obs, _, term, trunc, _ = env.step(a)
                frames.append(_render(env, path))
                if term or trunc:
                    break
    finally:
        with contextlib.suppress(Exception):
            env.close()
    return write_video(path, frames, fps=fps)


def _render(env, path) -> np.ndarray:
    try:
        frame = env.render()
    except UsageError:
        raise
    except Exception as e:  # GL context creation fails inside mujoco / PyOpenGL with assorted types
        gl = os.environ.get("MUJOCO_GL", "")
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise UsageError(f"--video {path}: offscreen rendering failed with MUJOCO_GL={gl} ({msg[:160]}); "
                         "set MUJOCO_GL=egl or MUJOCO_GL=osmesa to a backend this machine has, "
                         "or leave out --video") from e
    if frame is None:
        raise UsageError(f"--video {path}: the env returned no frame; it cannot render rgb_array")
    return frame
