"""Assistive tasks rebuilt natively in MuJoCo (thesis ch. 3, 5, 6; originally Assistive Gym).

Two-agent envs (actions and observations are dicts keyed "robot" and "human"):

* `hrirobust/ItchScratching-v0`  (`itch.py`, scene `assets/scene_itch.xml`)
* `hrirobust/Feeding-v0`         (`feeding.py`, scene `assets/scene_feeding.xml`)
* `hrirobust/AssistiveReacher-v0` (`reacher2d.py`, 2-D, numpy; thesis §5.4)

Robot-only envs with a static human (`wrappers.py`): `hrirobust/ItchScratchingStaticHuman-v0`
(itches on the side of the arm that faces the robot, `itch_mode="exposed"`: a still person cannot
offer the rest), `hrirobust/FeedingStaticHuman-v0`. Every id has a batched `vector_entry_point` with same-step
autoreset, so `hrirobust.rl.vec.make_vec_env` and `gymnasium.make_vec` step N envs in one process.
Scripted robots (`hrirobust.rl.scripted`'s controllers): `itch_expert.py` (itch scratching from
the robot's full observation) and `reacher2d.scripted_robot_action`. Task parameters (itch mode
and position, `human_action_penalty`, `reward_weights`, ...) are keyword arguments of the task
classes; docs/assistive.md describes control, rewards and info.
"""

from __future__ import annotations

import gymnasium as gym

EPISODE_STEPS = 200

TWO_AGENT = {
    "hrirobust/ItchScratching-v0": "itch",
    "hrirobust/Feeding-v0": "feeding",
    "hrirobust/AssistiveReacher-v0": "reacher",
}
ROBOT_ONLY = {
    "hrirobust/ItchScratchingStaticHuman-v0": "itch",
    "hrirobust/FeedingStaticHuman-v0": "feeding",
}

REGISTRATIONS = [
    dict(id="hrirobust/ItchScratching-v0", entry_point="hrirobust.envs.assistive.itch:ItchScratchingEnv",
         vector_entry_point="hrirobust.envs.assistive.itch:ItchScratchingVecEnv", max_episode_steps=EPISODE_STEPS),
    dict(id="hrirobust/Feeding-v0", entry_point="hrirobust.envs.assistive.feeding:FeedingEnv",
         vector_entry_point="hrirobust.envs.assistive.feeding:FeedingVecEnv", max_episode_steps=EPISODE_STEPS),
    dict(id="hrirobust/AssistiveReacher-v0", entry_point="hrirobust.envs.assistive.reacher2d:AssistiveReacherEnv",
         vector_entry_point="hrirobust.envs.assistive.reacher2d:AssistiveReacherVecEnv", max_episode_steps=40),
] + [
    # entry points in humans/: they load a human partner given as an artifact path (human=PATH)
    dict(id=env_id, entry_point="hrirobust.humans.partners:make_robot_env",
         vector_entry_point="hrirobust.humans.partners:make_robot_vec",
         max_episode_steps=EPISODE_STEPS,
         kwargs={"task": task, "human": "static", **({"itch_mode": "exposed"} if task == "itch" else {})})
    for env_id, task in ROBOT_ONLY.items()
]


def make_vec(env_id: str, num_envs: int, **kwargs) -> gym.vector.VectorEnv:
    """A batched assistive env with task kwargs (itch_s, human_action_penalty, ...)."""
    from hrirobust.core.errors import UsageError
    from hrirobust.envs import register_envs

    register_envs()
    if env_id not in TWO_AGENT and env_id not in ROBOT_ONLY:
        raise UsageError(f"--env {env_id!r} is not an assistive env; use one of "
                         f"{', '.join([*TWO_AGENT, *ROBOT_ONLY])}")
    try:
        env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
    except TypeError as e:
        raise UsageError(f"{env_id}: bad env parameter ({e})") from e
    env.env_id = env_id
    return env
