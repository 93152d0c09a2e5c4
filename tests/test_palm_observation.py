"""The thesis' observation model for PALM (§5.3 footnote): the robot sees the human only through the
change of their pose, never their joint command or force, in the window of PALM and of every
baseline, in training (`HistoryVecEnv`) and as RIGID's frozen partner (`PalmSession`)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hrirobust.envs.assistive.itch import ItchScratchingVecEnv
from hrirobust.envs.assistive.reacher2d import (
    CONTACT,
    ROBOT_STEP,
    AssistiveReacherVecEnv,
    fingertip,
    inverse_kinematics,
)
from hrirobust.palm.history import HistoryVecEnv
from hrirobust.palm.model import METHODS, PalmPolicy, TailLayout, pred_loss
from hrirobust.palm.partner import PalmSession

ACT = {"type": "box", "shape": [2], "low": [-1.0, -1.0], "high": [1.0, 1.0]}


def _poisoned(cls):
    """`cls` whose step hides what a robot cannot track: the human's action as the window would
    see it is NaN (the physics gets zeros) and so is the force the task reports."""

    class Poisoned(cls):
        def step(self, actions):
            sent = {"robot": actions["robot"], "human": np.zeros_like(np.asarray(actions["human"], dtype=np.float64))}
            obs, rew, term, trunc, info = super().step(sent)
            if "human_force" in info:
                info["human_force"] = np.full_like(info["human_force"], np.nan)
            return obs, rew, term, trunc, info

    return Poisoned


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("task", ["reacher", "itch"])
def test_no_method_reads_the_humans_action_or_force(method, task):
    if task == "reacher":
        base = _poisoned(AssistiveReacherVecEnv)(3, human_step=0.0, dynamics="hold", max_episode_steps=6)
    else:
        base = _poisoned(ItchScratchingVecEnv)(3, max_episode_steps=6, robot_observes_target=False)
    env = HistoryVecEnv(base, window=4)
    L = env.layout
    assert L.human_act_dim == base.human_pose_dim  # the pose change's size, not the action's
    torch.manual_seed(0)
    p = PalmPolicy(method, L, 3 if method.startswith("rma") else 0, {**ACT, "shape": [base.act_dims["robot"]],
                   "low": [-1.0] * base.act_dims["robot"], "high": [1.0] * base.act_dims["robot"]}, hidden=(8,))
    if method.startswith("rma"):
        p.phase.fill_(2)  # deployed RMA reads the window
    p.deployed = True
    session = PalmSession(p, L, 3, getattr(base, "scripted_human", False), "pose", base.human_pose_scale)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for t in range(9):  # across an autoreset
        a = p.act(obs["robot"], deterministic=True)
        assert np.isfinite(obs["robot"]).all() and np.isfinite(a).all(), t
        np.testing.assert_array_equal(session.act(base._obs["robot"]), a)  # RIGID's partner: the same window
        np.testing.assert_array_equal(session.window(), obs["robot"])
        act = {"robot": rng.uniform(-1, 1, (3, base.act_dims["robot"])), "human": np.full((3, base.act_dims["human"]), np.nan)}
        obs, _, term, trunc, info = env.step(act)
        session.observe(act, info, np.asarray(term) | np.asarray(trunc))
    with pytest.raises(AssertionError):  # the first version's window reads the human's action
        old = HistoryVecEnv(_poisoned(AssistiveReacherVecEnv)(3, human_step=0.0, dynamics="hold"), 4, "action")
        old.reset(seed=0)
        o, *_ = old.step({"robot": np.zeros((3, 2)), "human": np.full((3, 2), np.nan)})
        assert np.isfinite(o["robot"]).all()


def _reach(env: AssistiveReacherVecEnv) -> np.ndarray:
    """Move the fingertip onto the human; hold still once in contact (the pair then drifts by
    the push alone)."""
    tip = fingertip(env.q)
    goal = np.where((np.linalg.norm(tip - env.h, axis=1) < CONTACT)[:, None], tip, env.h)
    dq = inverse_kinematics(goal, env.q[:, 1]) - env.q
    dq[:, 0] = (dq[:, 0] + np.pi) % (2 * np.pi) - np.pi
    return np.clip(dq / ROBOT_STEP["hold"], -1, 1)


def test_two_reacher_humans_that_differ_only_in_how_they_move_get_separate_latents():
    """Two scripted reacher humans, alpha_H = 0 and pi / 2 (same k_H): the robot observes neither
    the push nor the target, only where the human goes. PALM's L_pred, trained on windows of
    pose changes to predict the next pose change, puts the two in separate clusters of z."""
    N, alphas = 64, np.where(np.arange(64) % 2 == 0, 0.0, np.pi / 2)
    base = AssistiveReacherVecEnv(N, human_step=0.0, dynamics="hold")
    base.row_params = lambda rows: {"alpha_h": alphas[rows], "k_h": np.ones(len(rows))}
    env = HistoryVecEnv(base, window=4)
    L = env.layout
    T = TailLayout(L.robot_act_dim, L.human_act_dim)
    obs, _ = env.reset(seed=0)
    raws, held = [], []
    for _ in range(base.max_episode_steps - 1):
        row = np.zeros((N, L.dim + T.dim))
        row[:, :L.dim] = obs["robot"]
        was_held = L.unflatten(obs["robot"])[:, :, 10].sum(1) == 4  # held through the window: its changes are the push
        obs, _, _, _, info = env.step({"robot": _reach(base), "human": np.zeros((N, 2))})
        row[:, L.dim + T.human.start:L.dim + T.human.stop] = info["human_pose_change"] / base.human_pose_scale
        raws.append(row)
        held.append(was_held)
    raw = np.concatenate(raws).astype(np.float32)
    held = np.concatenate(held)
    who = np.tile(np.arange(N) % 2, len(raws))
    assert held.sum() > 200
    torch.manual_seed(0)
    p = PalmPolicy("palm", L, 0, ACT, hidden=(8,))
    p.update_obs_stats(raw)
    x, r = p.norm_obs(raw), torch.from_numpy(raw)
    opt = torch.optim.Adam(p.encoder_parameters() + p.decoder_parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)
    first = float(pred_loss(p, x, r, 0.1, gen).detach())
    for _ in range(300):
        loss = pred_loss(p, x, r, 0.1, gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.5 * first
    with torch.no_grad():
        mu = p.encode(x[torch.from_numpy(held)])[0].numpy()
    g = who[held]
    m0, m1 = mu[g == 0].mean(0), mu[g == 1].mean(0)
    side = (mu - 0.5 * (m0 + m1)) @ (m1 - m0) > 0  # the nearer of the two means
    assert (side == (g == 1)).mean() > 0.9  # 0.96 when written; chance is 0.5
