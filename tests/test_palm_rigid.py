"""RIGID against a PALM robot (issue 32 item 5): the robot, a frozen stateful partner, rebuilds its
window from the episode as it happens, step for step what `HistoryVecEnv` gives it; resets clear
it; plain policies are unaffected; rigid-adversary and rigid-frontier take a palm-model as --robot."""

from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest
from helpers import make_population, one_line_error, tiny_cooptimize_args

from hrirobust.envs.assistive.reacher2d import AssistiveReacherVecEnv, fingertip
from hrirobust.envs.assistive.wrappers import FixedPartnerVecEnv
from hrirobust.palm.history import HistoryVecEnv
from hrirobust.palm.partner import PalmPartner

ENV = "hrirobust/AssistiveReacher-v0"
POP = "env: hrirobust/AssistiveReacher-v0\npenalties: [3.0]\nreacher: {train: 2, test: 1}\n"
TINY = ["--steps", "320", "--num-envs", "4", "--set", "ppo.n_steps=40", "--set", "ppo.minibatch_size=80",
        "--set", "ppo.epochs=1", "--set", "ppo.hidden=16"]
MEMBER = "test0-cp3-s0"


@pytest.fixture(scope="module")
def palm(tmp_path_factory):
    """A tiny PALM robot of a tiny reacher population, its canonical data with a test member."""
    from hrirobust.cli.main import run
    from hrirobust.core.trajectories import save_pair_trajectories
    from hrirobust.humans.population import load_member
    from hrirobust.palm import load_model
    from hrirobust.rl.pair_rollout import pair_rollout

    d = tmp_path_factory.mktemp("palm-rigid")
    pop = make_population(d, POP, *tiny_cooptimize_args(80, 20))
    assert run(["palm-train", "--population", str(pop), "--method", "palm", *TINY, "--out", str(d / "palm")]) == 0
    policy, _, meta = load_model(d / "palm")
    member = load_member(pop, MEMBER)
    robot = PalmPartner(policy, meta["env_id"], meta["env_kwargs"], str(d / "palm"))
    canon = pair_rollout(ENV, robot, member["human"], 8, np.random.default_rng(0), env_kwargs=member["env_kwargs"],
                         deterministic=False, num_envs=4)
    save_pair_trajectories(d / "canonical", canon)
    return {"dir": d, "pop": pop, "model": d / "palm", "policy": policy, "meta": meta, "member": member,
            "canonical": canon}


class Spy:
    """A policy that records every observation it is asked to act on."""

    def __init__(self, policy):
        self.policy, self.seen = policy, []

    def __getattr__(self, name):
        if name == "policy":
            raise AttributeError(name)
        return getattr(self.policy, name)

    def act(self, obs, deterministic=True, rng=None):
        self.seen.append(np.array(obs, dtype=np.float64, copy=True))
        return self.policy.act(obs, deterministic=deterministic, rng=rng)


def _fixed_partner_windows(policy, env_kwargs, robot_side: str, steps=13, hold=False):
    """(windows the robot acted on, human observations) of a human-learner env whose robot is
    `policy` reading a `HistoryVecEnv` (robot_side "history") or a `PalmPartner` ("partner")."""
    spy = Spy(policy)
    task = AssistiveReacherVecEnv(3, max_episode_steps=5, **env_kwargs)
    if robot_side == "history":
        env = FixedPartnerVecEnv(HistoryVecEnv(task, policy.layout.window), "human", spy, deterministic=False,
                                 rng=np.random.default_rng(7))
    else:
        env = FixedPartnerVecEnv(task, "human", PalmPartner(spy, ENV), deterministic=False,
                                 rng=np.random.default_rng(7))
    obs, _ = env.reset(seed=3)
    acts = np.random.default_rng(1).uniform(-1.6, 1.6, (steps, 3, 2))  # some outside [-1, 1]: clipped
    out = [obs]
    for a in acts:
        if hold:
            task.h[:] = fingertip(task.q)  # every row holds its human: the scripted push is not zero
        obs, rew, *_ = env.step(a)
        out += [obs, rew]
    return spy.seen, out


@pytest.mark.parametrize("kwargs", [{}, {"human_step": 0.0, "dynamics": "hold"}], ids=["learned", "scripted"])
def test_the_partner_window_equals_the_history_envs_in_a_fixed_partner_env(palm, kwargs):
    """Same seeds, same human actions: the PALM robot as a `PalmPartner` of the plain task acts on
    the very windows (bit for bit) it reads in a `HistoryVecEnv`, across autoresets, with the
    scripted human's push as the human action where the task scripts it."""
    hold = bool(kwargs)
    want, env_want = _fixed_partner_windows(palm["policy"], kwargs, "history", hold=hold)
    got, env_got = _fixed_partner_windows(palm["policy"], kwargs, "partner", hold=hold)
    assert len(got) == len(want) == 13
    for w, g in zip(want, got):
        np.testing.assert_array_equal(g, w)
    for w, g in zip(env_want, env_got):
        np.testing.assert_array_equal(g, w)
    L = palm["policy"].layout
    win = np.stack(got).reshape(13, 3, L.window, L.entry)
    assert (win[4:, :, :, -1].sum(-1) == L.window).any()  # full windows: there is a history
    assert (win[5, :, :-1] == 0).all() and (win[5, :, -1, -1] == 1).all()  # step 5 starts new episodes
    if hold:
        assert np.abs(win[1:, :, -2, L.obs_dim:L.obs_dim + 2]).max() >= 0.5  # the push, not the policy's action


class _Replay:
    """A two-agent task that replays a session's recorded robot observations and step outcomes."""

    def __init__(self, log, layout):
        self.log, self.num_envs, self.scripted_human = log, log["n"], log["scripted"]
        self.obs_dims = {"robot": layout.obs_dim, "human": 1}
        self.act_dims = {"robot": layout.robot_act_dim, "human": 2}
        self.human_pose_dim, self.human_pose_scale = layout.human_act_dim, log["pose_scale"]
        box = lambda n: gym.spaces.Box(-np.inf, np.inf, (n,), np.float64)  # noqa: E731
        self.single_observation_space = gym.spaces.Dict({"robot": box(layout.obs_dim), "human": box(1)})
        self.single_action_space = gym.spaces.Dict({"robot": box(2), "human": box(2)})
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.k = 0

    def _obs(self):
        return {"robot": self.log["obs"][self.k], "human": np.zeros((self.num_envs, 1))}

    def reset(self, seed=None, options=None):
        self.k = 0
        return self._obs(), {}

    def step(self, actions):
        k = self.k
        self.k += 1
        return (self._obs(), np.zeros(self.num_envs), self.log["done"][k], np.zeros(self.num_envs, bool),
                self.log["info"][k])


class _Recorder:
    """A PALM partner whose sessions log what they saw: the robot's observations, the windows its
    policy acted on, the actions, infos and ends of every step."""

    def __init__(self, partner: PalmPartner):
        self.partner, self.spy, self.logs = partner, partner.policy, []

    def __getattr__(self, name):
        if name == "partner":
            raise AttributeError(name)
        return getattr(self.partner, name)

    def begin(self, env):
        inner = self.partner.begin(env)
        log = {"n": env.num_envs, "scripted": bool(getattr(env, "scripted_human", False)),
               "pose_scale": getattr(env, "human_pose_scale", 1.0),
               "obs": [], "win": [], "act": [], "info": [], "done": []}
        self.logs.append(log)
        rec = self

        class Session:
            def act(self, obs, deterministic=True, rng=None):
                n = len(rec.spy.seen)
                a = inner.act(obs, deterministic, rng)
                assert len(rec.spy.seen) == n + 1
                log["obs"].append(np.array(obs, dtype=np.float64, copy=True))
                log["win"].append(rec.spy.seen[-1])
                return a

            def observe(self, actions, info, done):
                log["act"].append({k: np.array(v, copy=True) for k, v in actions.items()})
                log["info"].append({k: np.array(info[k], copy=True) for k in ("human_force", "human_pose_change") if k in info})
                log["done"].append(np.array(done, copy=True))
                inner.observe(actions, info, done)

        return Session()


def test_a_tiny_adversary_against_a_palm_robot_sees_history_env_windows(palm):
    """A tiny RIGID adversary run (warm-up rollouts, PPO against the frozen robot, scoring): every
    window the PALM robot acted on is the window a `HistoryVecEnv` builds from the same episode,
    and every episode's first window holds that step alone."""
    from hrirobust.rigid.adversary import AdversaryConfig, _adversary_ppo, train_adversary

    L = palm["policy"].layout
    rec = _Recorder(PalmPartner(Spy(palm["policy"]), ENV, palm["meta"]["env_kwargs"]))
    ppo = dataclasses.replace(_adversary_ppo(), total_steps=1280, num_envs=4, n_steps=40, minibatch_size=80, epochs=1)
    before = {k: v.clone() for k, v in palm["policy"].state_dict().items()}
    cfg = AdversaryConfig(lam=1.0, ppo=ppo, eval_episodes=4, disc_warmup=2, disc_steps=1,
                          return_range=(-10.0, -60.0))
    res = train_adversary(rec, palm["member"]["human"], palm["canonical"], cfg)
    m = res["metrics"]
    assert 0 <= m["naturalness"] <= 1 and 0 <= m["adversarialness"] <= 1 and m["train_steps"] >= 1280
    assert len(rec.logs) >= 3  # the warm-up rollout, PPO's env and the scoring rollout: a session each
    resets = 0
    for log in rec.logs:
        hist = HistoryVecEnv(_Replay(log, L), L.window)
        obs, _ = hist.reset()
        for k, seen in enumerate(log["win"]):
            np.testing.assert_array_equal(seen, obs["robot"], err_msg=f"step {k}")
            if k > 0 and log["done"][k - 1].any():
                rows = np.flatnonzero(log["done"][k - 1])
                w = seen.reshape(-1, L.window, L.entry)[rows]
                assert (w[:, :-1] == 0).all() and (w[:, -1, L.obs_dim:] == [0, 0, 0, 0, 1]).all()
                resets += len(rows)
            if k + 1 < len(log["win"]):
                obs, *_ = hist.step(log["act"][k])
    assert resets >= 8  # 40-step episodes: PPO's 320 steps per row and the rollouts end several
    assert sum(len(log["win"]) * log["n"] for log in rec.logs) >= 1280 + 2 * 4 * 40  # every step of every row
    for k, v in palm["policy"].state_dict().items():
        assert (v == before[k]).all(), k


def test_plain_policy_partners_roll_out_bit_identically(palm):
    """A plain policy partner is used as it was: `FixedPartnerVecEnv` acts as the loop that calls
    its `act` on the partner's observation and steps the task, and `pair_rollout_env` gives the
    same trajectories as with a stateful partner that only passes its policy through."""
    from hrirobust.rl.pair_rollout import pair_rollout_env

    human = palm["member"]["human"]
    kw = palm["member"]["env_kwargs"]
    env = FixedPartnerVecEnv(AssistiveReacherVecEnv(3, **kw), "robot", human, deterministic=False,
                             rng=np.random.default_rng(5))
    task = AssistiveReacherVecEnv(3, **kw)
    rng = np.random.default_rng([4, 1])  # a seeded reset reseeds the partner's noise
    a = np.random.default_rng(2).uniform(-1, 1, (45, 3, 2))
    o1, _ = env.reset(seed=4)
    o2, _ = task.reset(seed=4)
    ph = o2["human"]
    np.testing.assert_array_equal(o1, o2["robot"])
    for t in range(45):
        r1 = env.step(a[t])
        o2, *r2 = task.step({"robot": a[t], "human": human.act(ph, deterministic=False, rng=rng)})
        ph = o2["human"]
        np.testing.assert_array_equal(r1[0], o2["robot"])
        for x, y in zip(r1[1:4], r2[:3]):
            np.testing.assert_array_equal(x, y)

    class PassThrough:
        def __init__(self, policy):
            self.policy, self.obs_dim, self.act_dim = policy, policy.obs_dim, policy.act_dim
            self.sessions = 0

        def begin(self, env):
            self.sessions += 1
            return self.policy

    robot = palm["member"]["robot"]
    runs = []
    for partner in (robot, PassThrough(robot)):
        runs.append(pair_rollout_env(AssistiveReacherVecEnv(3, **kw), partner, human, 5, np.random.default_rng(9),
                                     deterministic=False))
    assert runs[1] is not None and partner.sessions == 1
    for f in dataclasses.fields(runs[0]):
        x, y = getattr(runs[0], f.name), getattr(runs[1], f.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)


def test_rigid_verbs_take_a_palm_robot(palm, cli, tmp_path):
    """rigid-adversary and rigid-frontier (workers in spawned processes, which load the robot by
    the loader the driver registered) with a palm-model as --robot; a canonical of another env,
    or the PALM robot given as the human, is one line and exit 2."""
    model, canonical = str(palm["model"]), str(palm["dir"] / "canonical")
    human = f"{palm['pop']}#{MEMBER}"
    code, out, err = cli("rigid-adversary", "--robot", model, "--human", human, "--canonical", canonical,
                         "--lambda", "0.1", "--out", tmp_path / "adv", "--format", "json",
                         "--set", "ppo.total_steps=640", "--set", "ppo.num_envs=4", "--set", "ppo.n_steps=40",
                         "--set", "ppo.minibatch_size=80", "--set", "eval_episodes=2", "--set", "disc_warmup=1",
                         "--set", "return_range=-10,-60")
    assert code == 0, err
    row = json.loads(out.strip().splitlines()[-1])
    assert 0 <= row["naturalness"] <= 1 and 0 <= row["adversarialness"] <= 1
    code, out, err = cli("rigid-frontier", "--robot", model, "--human", human, "--canonical", canonical,
                         "--out", tmp_path / "fr", "--format", "json", "--steps", "640", "--jobs", "2",
                         "--set", "adversary.ppo.num_envs=4", "--set", "adversary.ppo.n_steps=40",
                         "--set", "adversary.ppo.minibatch_size=80", "--set", "adversary.eval_episodes=2",
                         "--set", "adversary.disc_warmup=1", "--set", "adversary.return_range=-10,-60",
                         "--rounds", "1", "--per-round", "2", "--seeds", "1",
                         "--no-videos")
    assert code == 0, err
    assert json.loads(out.strip().splitlines()[-1])["runs"] == 2
    code, _, err = cli("rigid-adversary", "--robot", model, "--human", model, "--canonical", canonical,
                       "--out", tmp_path / "bad")
    one_line_error(code, err, "is a PALM robot", "give it as --robot")
    from hrirobust.core.trajectories import save_pair_trajectories
    from hrirobust.rl.pair_rollout import pair_rollout

    itch = pair_rollout("hrirobust/ItchScratching-v0", None, None, 1, np.random.default_rng(0), max_steps=3)
    save_pair_trajectories(tmp_path / "itch", itch)
    code, _, err = cli("rigid-adversary", "--robot", model, "--human", "static", "--canonical", tmp_path / "itch",
                       "--out", tmp_path / "bad")
    one_line_error(code, err, "is from hrirobust/ItchScratching-v0", f"--robot was trained on {ENV}")
    assert not (tmp_path / "bad").exists()


def test_a_render_with_a_palm_robot_steps_its_window(palm, tmp_path):
    """`render_episode` (a frontier's videos) gives the PALM robot a session and tells it every step."""
    from hrirobust.envs.assistive.render import render_episode

    spy = Spy(palm["policy"])
    res = render_episode(ENV, PalmPartner(spy, ENV), palm["member"]["human"], tmp_path / "v.gif", steps=6,
                         width=48, height=36, env_kwargs=palm["member"]["env_kwargs"])
    assert res["frames"] == 7 and len(spy.seen) == 6
    L = palm["policy"].layout
    assert spy.seen[-1].reshape(L.window, L.entry)[:, -1].tolist() == [1.0] * L.window
