"""The scripted itch scratcher (`hrirobust.envs.assistive.itch_expert`, controller "itch-scratch"):
a function of the robot's full observation that strokes the skin round the itch.

Measured (200 episodes per cell, seed 1, `ItchScratchingVecEnv` with `hold_still("human")`, or a
human sending uniform [-0.3, 0.3] actions; success = 25 scratches; the controller is tuned on
seed 0):

| itch_mode | static, 100 steps | static, 200 steps | random human, 100 | random human, 200 |
|---|---|---|---|---|
| two_point | 0.92 | 1.00 | 0.20 | 0.45 |
| line | 0.84 | 0.97 | 0.17 | 0.33 |
| exposed | 0.46 | 0.80 | 0.08 | 0.49 |

What limits it: the tip's contact with the arm chatters at the 0.01 s time step (force at the last
sub-step is 0 in ~40% of the stroking steps), so about a third of the steps score; at 100 steps
that is 25-30 scratches, at the edge of success. "exposed" also has itches it cannot reach
(theta near 0.3 pi, the inner side) or presses too hard at (next to the wrist).
"""

from __future__ import annotations

import json

import numpy as np

from hrirobust.envs.assistive import make_vec
from hrirobust.envs.assistive.itch_expert import scripted_robot_action
from hrirobust.humans.mixture import batched_partners
from hrirobust.rl.policies import policy_from_spec
from hrirobust.rl.scripted import ScriptedPolicy, StackedScripted, scripted_expert

STATIC = "hrirobust/ItchScratchingStaticHuman-v0"


def _success(robot, n: int, steps: int, seed: int = 0, **kw) -> tuple[np.ndarray, np.ndarray]:
    """(success, scratches) of n static-human episodes of `steps` steps with robot(obs)."""
    env = make_vec(STATIC, n, max_episode_steps=steps, **kw)
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        obs, _, _, trunc, info = env.step(robot(obs))
    assert trunc.all()  # the step that ended every episode: its info is theirs
    env.close()
    return info["success"], info["scratches"]


def test_the_scripted_scratcher_succeeds_with_a_static_human():
    name = scripted_expert(STATIC, {"itch_mode": "two_point"})
    policy = ScriptedPolicy(name, {})
    success, scratches = _success(policy.act, 100, 200, itch_mode="two_point")
    assert success.mean() >= 0.95, scratches
    assert np.median(scratches) > 40


def test_the_scratcher_needs_the_itch_it_is_shown():
    """Privileged: shown an itch 0.2 m off, it scratches there and scores (almost) nothing."""
    shift = np.array([0.0, 0.0, 0.2])

    def wrong(obs):
        o = np.array(obs, dtype=np.float64)
        o[:, 10:13] += shift  # the target
        o[:, 7:10] -= shift  # tool - target
        return scripted_robot_action(o)

    success, scratches = _success(wrong, 20, 200, itch_mode="two_point")
    assert success.mean() <= 0.05 and scratches.mean() < 3


def test_the_itch_controller_is_registered_and_round_trips():
    assert scripted_expert("hrirobust/ItchScratching-v0", {}) == "itch-scratch"
    assert scripted_expert(STATIC, {"itch_mode": "line"}) == "itch-scratch"
    assert scripted_expert("hrirobust/ItchScratching-v0", {"robot_observes_target": False}) is None
    p = ScriptedPolicy("itch-scratch", {})
    q = policy_from_spec(json.loads(json.dumps(p.spec())), {})
    obs = make_vec(STATIC, 5).reset(seed=3)[0]
    a = p.act(obs)
    assert a.shape == (5, 7) and a.dtype == np.float32 and np.abs(a).max() <= 1.0
    np.testing.assert_array_equal(a, q.act(obs, deterministic=False, rng=np.random.default_rng(0)))
    stacked = batched_partners([p, ScriptedPolicy("itch-scratch", {})], 2)
    assert isinstance(stacked, StackedScripted) and len(stacked) == 2
    np.testing.assert_allclose(stacked.act(obs, np.array([0, 1, 1, 0, 1])), a, atol=1e-6)
