"""Fixed-seed rollouts of the assistive envs are bit-identical to a recorded golden.

The golden (tests/data/assistive_rollouts_golden.json) holds, per rollout, a SHA-256 of every
observation, reward, flag and info value the env returned (type, dtype, shape and bytes), hashed
after the whole rollout, so a value the env changed after returning it (an alias of an internal
buffer) differs too. It was recorded from main's code before the step bookkeeping was trimmed
(issue 29 item 4): trimming may change how values are computed, never what they are.

Regenerate (only when a value is meant to change, with a reason in the commit):
`PYTHONPATH=. python tests/test_assistive_golden.py --write`.
MuJoCo results are only bit-stable for one MuJoCo version on one machine kind: the test skips on
another MuJoCo version than the golden's.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

GOLDEN = Path(__file__).parent / "data" / "assistive_rollouts_golden.json"
STEPS = 50


def _feed(h, x) -> None:
    """Hash x canonically: dicts by sorted key, arrays by dtype, shape and bytes, scalars by type."""
    if isinstance(x, dict):
        h.update(b"{")
        for k in sorted(x):
            h.update(repr(k).encode())
            _feed(h, x[k])
        h.update(b"}")
    elif isinstance(x, (list, tuple)):
        h.update(b"[")
        for v in x:
            _feed(h, v)
        h.update(b"]")
    elif isinstance(x, np.ndarray) or isinstance(x, np.generic):
        a = np.ascontiguousarray(x)
        h.update(f"{type(x).__name__}:{a.dtype.str}:{a.shape}:".encode())
        h.update(a.tobytes())
    else:
        h.update(f"{type(x).__name__}:{x!r};".encode())


def _digests(record: list[tuple]) -> dict[str, str]:
    """One digest per stream (reset, obs, reward, terminated, truncated, info key)."""
    streams: dict[str, hashlib._Hash] = {}

    def put(name, value):
        _feed(streams.setdefault(name, hashlib.sha256()), value)

    for kind, *vals in record:
        if kind == "reset":
            obs, info = vals
            put("reset_obs", obs)
            put("reset_info", info)
        else:
            obs, rew, term, trunc, info = vals
            put("obs", obs)
            put("reward", rew)
            put("terminated", term)
            put("truncated", trunc)
            put("info_keys", sorted(info))
            for k, v in info.items():
                put(f"info/{k}", v)
    return {k: h.hexdigest() for k, h in sorted(streams.items())}


def _vec_rollout(env, num_envs: int, seed: int, scale: float = 1.0, place: float | None = None) -> dict[str, str]:
    rng = np.random.default_rng(seed + 100)
    record = [("reset", *env.reset(seed=seed))]
    if place is not None:  # the tool at the itch: contacts near the target, scratches
        from hrirobust.envs.assistive.itch import place_tool

        for row in range(num_envs):
            place_tool(env, row, place)
    for _ in range(STEPS):
        act = {k: scale * rng.uniform(-1.2, 1.2, (num_envs, *s.shape)) for k, s in env.single_action_space.spaces.items()}
        record.append(("step", *env.step(act)))
    env.close()
    return _digests(record)


def _single_rollout(env_id: str, seed: int) -> dict[str, str]:
    from hrirobust.envs import make

    env = make(env_id)
    rng = np.random.default_rng(seed + 100)
    record = [("reset", *env.reset(seed=seed))]
    for _ in range(STEPS):
        act = {k: rng.uniform(-1, 1, s.shape).astype(np.float32) for k, s in env.action_space.spaces.items()}
        out = env.step(act)
        record.append(("step", *out))
        if out[2] or out[3]:
            record.append(("reset", *env.reset()))
    env.close()
    return _digests(record)


def rollouts() -> dict[str, dict[str, str]]:
    from hrirobust.envs.assistive.feeding import FeedingVecEnv
    from hrirobust.envs.assistive.itch import ItchScratchingVecEnv
    from hrirobust.envs.assistive.reacher2d import AssistiveReacherVecEnv

    return {
        # autoresets at steps 20 and 40 (final_obs, reset_params)
        "itch_vec4_random": _vec_rollout(ItchScratchingVecEnv(4, max_episode_steps=20), 4, 0),
        "itch_vec3_rigid_hidden_target": _vec_rollout(
            ItchScratchingVecEnv(3, max_episode_steps=17, reward_weights="rigid", robot_observes_target=False,
                                 human_action_penalty=0.5, itch_mode="two_point"), 3, 1),
        # the tool placed on the itch and moved gently: scratches, forces at the target
        "itch_vec2_scratching": _vec_rollout(ItchScratchingVecEnv(2, max_episode_steps=30, itch_s=0.7,
                                                                  itch_theta=-1.2), 2, 2, scale=0.3, place=0.002),
        "itch_single": _single_rollout("hrirobust/ItchScratching-v0", 3),
        "feeding_vec3_random": _vec_rollout(FeedingVecEnv(3, max_episode_steps=20), 3, 4),
        "reacher_vec4_random": _vec_rollout(AssistiveReacherVecEnv(4), 4, 5),
    }


def test_fixed_seed_rollouts_are_bit_identical_to_the_golden():
    golden = json.loads(GOLDEN.read_text())
    if golden["mujoco"] != mujoco.__version__:
        pytest.skip(f"golden recorded with MuJoCo {golden['mujoco']}, this is {mujoco.__version__}")
    got = rollouts()
    diff = {(name, k) for name, want in golden["rollouts"].items() for k in set(want) | set(got[name])
            if want.get(k) != got[name].get(k)}
    assert set(got) == set(golden["rollouts"])
    assert not diff, f"streams that differ from the golden: {sorted(diff)}"


if __name__ == "__main__":
    if "--write" not in sys.argv:
        sys.exit("usage: PYTHONPATH=. python tests/test_assistive_golden.py --write")
    GOLDEN.write_text(json.dumps({"mujoco": mujoco.__version__, "numpy": np.__version__, "rollouts": rollouts()},
                                 indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}")
