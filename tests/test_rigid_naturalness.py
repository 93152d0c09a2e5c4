"""RIGID naturalness measures (thesis §6.2-6.4): the LS-GAN optimum's closed form, the logistic
discriminator's density ratio, MMD, the key features per env, and the rigid-naturalness verb."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from hrirobust.core.errors import UsageError
from hrirobust.rigid import features as feat
from hrirobust.rigid import measures as nat

torch.set_num_threads(1)

RNG = np.random.default_rng(0)
CANON_1D = RNG.normal(0.0, 1.0, (20000, 1)).astype(np.float32)
OTHER_1D = RNG.normal(1.0, 1.0, (20000, 1)).astype(np.float32)
"""p_H = N(0, 1), p = N(1, 1): p / p_H = exp(x - 1/2)."""
GRID = np.linspace(-1.0, 2.0, 31, dtype=np.float32)[:, None]


def _gauss(x, mu):
    return np.exp(-0.5 * (x - mu) ** 2) / np.sqrt(2 * np.pi)


def _plain(**cfg):
    """No instance noise and no gradient penalty: the optimum is then the textbook one."""
    return {"noise_scale": 0.0, "grad_penalty": 0.0, "hidden": (16, 16), "lr": 5e-3, "batch_size": 512, **cfg}


@pytest.mark.parametrize("weights,targets", [((1.0, 1.0), (1.0, -1.0)), ((4.0, 1.0), (1.0, -1.0)),
                                             ((1.0, 1.0), (0.5, -1.5))])
def test_lsgan_optimum_matches_closed_form(weights, targets):
    wc, wo = weights
    a, b = targets
    m = nat.make_measure("lsgan", 1, **_plain(canonical_weight=wc, other_weight=wo, target_other=a,
                                               target_canonical=b))
    m.fit(CANON_1D, OTHER_1D, steps=400)
    ph, p = _gauss(GRID[:, 0], 0.0), _gauss(GRID[:, 0], 1.0)
    closed = (wc * b * ph + wo * a * p) / (wc * ph + wo * p)  # thesis §6.3: D* = (b p_H + a p) / (p_H + p)
    assert np.allclose(m.optimum(ph, p), closed)
    assert np.abs(m.score(GRID) - closed).max() < 0.08
    # p_canonical is the posterior w_c p_H / (w_c p_H + w_o p) at the optimum
    assert np.abs(m.p_canonical(GRID) - wc * ph / (wc * ph + wo * p)).max() < 0.05


def test_logistic_discriminator_recovers_density_ratio():
    m = nat.make_measure("kl", 1, **_plain())  # default class weights 4:1; log_ratio undoes them
    m.fit(CANON_1D, OTHER_1D, steps=400)
    true = GRID[:, 0] - 0.5  # log(p / p_H)
    assert np.abs(m.log_ratio(GRID) - true).max() < 0.15
    # D* = log(w_o p / (w_c p_H)); the divergence is E_p[log p/p_H] = KL(N(1,1) || N(0,1)) = 1/2
    assert np.abs(m.score(GRID) - (true + np.log(1 / 4))).max() < 0.15
    assert m.divergence(CANON_1D[:4000], OTHER_1D[:4000]) == pytest.approx(0.5, abs=0.08)


def test_mmd_of_a_set_with_itself_is_zero_and_shifted_sets_are_positive():
    x = RNG.normal(0, 1, (400, 3))
    y = RNG.normal(0, 1, (400, 3))
    z = RNG.normal(0.7, 1, (400, 3))
    assert nat.mmd2(x, x, unbiased=False) == pytest.approx(0.0, abs=1e-12)
    assert abs(nat.mmd2(x, x)) < 5e-3 and abs(nat.mmd2(x, y)) < 5e-3
    assert nat.mmd2(x, z) > 0.05 and nat.mmd2(x, z) > 10 * abs(nat.mmd2(x, y))
    assert nat.mmd2(x, RNG.normal(1.5, 1, (400, 3))) > nat.mmd2(x, z)

    m = nat.make_measure("mmd", 3)
    m.fit(x.astype(np.float32), z.astype(np.float32))
    assert abs(m.divergence(x, x)) < 5e-3 and m.divergence(x, z) > 0.05
    # the witness (the cost) is higher on the shifted set
    assert m.cost(z).mean() > 0 > m.cost(x).mean()
    # naturalness is typicality under the canonical states: high for the canonical distribution,
    # lower for a shifted one that overlaps it, near zero for one far off
    far = RNG.normal(4.0, 1, (400, 3))
    assert m.naturalness(y) > 0.9 and m.naturalness(y) > m.naturalness(z) > m.naturalness(far)
    assert m.naturalness(far) < 0.1


@pytest.mark.parametrize("method", nat.METHODS)
def test_every_measure_separates_and_round_trips(method, tmp_path):
    rng = np.random.default_rng(1)
    c = rng.normal(0, 1, (1000, 4)).astype(np.float32)
    o = rng.normal(2.0, 1, (1000, 4)).astype(np.float32)
    m = nat.make_measure(method, 4)
    stats = m.update(c, o)
    assert all(np.isfinite(v) for v in stats.values())
    m.fit(c, o, steps=200)
    assert m.naturalness(c) > 0.8 and m.naturalness(o) < 0.3
    assert m.cost(o).mean() > m.cost(c).mean()
    assert np.array_equal(m.is_canonical(o), m.p_canonical(o) > 0.5)
    p = m.p_canonical(o)
    assert p.shape == (1000,) and p.dtype == np.float32 and ((p >= 0) & (p <= 1)).all()
    if method == "lsgan":  # the hinge cost: 0 on states classed canonical, D^2 / 2 <= 0.5 elsewhere
        assert (m.cost(c)[m.is_canonical(c)] == 0).all() and m.cost(o).max() <= 0.5
        d = np.clip(m.score(o), -1, 1)
        eq66 = nat.make_measure("lsgan", 4, cost_form="eq6.6")
        eq66.load_state_dict(m.state_dict())
        assert np.allclose(eq66.cost(o), d * d / 2)
    # state round trip, in memory and through an artifact
    again = nat.measure_from_state(m.state_dict())
    assert np.allclose(again.score(o), m.score(o)) and again.updates == m.updates
    from hrirobust.core.artifacts import write_artifact

    with write_artifact(tmp_path / "m", "rigid-naturalness") as w:
        nat.save_measure(w, m)
    loaded = nat.load_measure(tmp_path / "m")
    assert loaded.method == method and np.allclose(loaded.cost(o), m.cost(o))
    # training continues from a loaded state
    loaded.update(c, o)
    assert loaded.updates == m.updates + 1


def test_noise_is_ten_times_the_feature_std_annealed():
    rng = np.random.default_rng(2)
    c = (rng.normal(0, 1, (2000, 3)) * [1.0, 5.0, 0.0]).astype(np.float32)  # the third is constant
    m = nat.make_measure("lsgan", 3, batch_size=32)
    m.update(c, c + 1)
    # standardised units: 10 x (std / std) for varying features, no noise on a constant one
    assert np.allclose(m.noise_std, [10 * 0.98, 10 * 0.98, 0.0], atol=1e-5)
    for _ in range(9):
        m.update(c, c + 1)
    assert np.allclose(m.noise_std[:2], 10 * 0.98 ** 10, atol=1e-5)


def test_bad_settings_are_usage_errors():
    with pytest.raises(UsageError, match="bogus"):
        nat.make_measure("bogus", 3)
    with pytest.raises(UsageError, match="nonsense"):
        nat.make_measure("lsgan", 3, nonsense=1)
    with pytest.raises(UsageError, match="lr"):
        nat.make_measure("lsgan", 3, lr=-1.0)
    m = nat.make_measure("kl", 3)
    with pytest.raises(ValueError):
        m.update(np.zeros((4, 2)), np.zeros((4, 3)))


# --- key features -----------------------------------------------------------------------------

def test_key_feature_names_match_columns():
    for env_id, spec in feat.KEY_FEATURES.items():
        d = 1 + max(c for _, c in spec.state + spec.velocity)
        o = np.random.default_rng(0).normal(size=(5, 7, d + 1))
        x = feat.key_features_from_obs(env_id, o, o + 1)
        assert x.shape == (5, 7, len(feat.key_feature_names(env_id))) and x.dtype == np.float32
    with pytest.raises(UsageError):
        feat.key_feature_names("hrirobust/Reacher-v0")


def test_itch_key_features_read_pose_velocity_and_forces():
    from hrirobust.envs.assistive.itch import ItchScratchingVecEnv

    env = ItchScratchingVecEnv(num_envs=2, max_episode_steps=5)
    obs, _ = env.reset(seed=0)
    tool0, q0 = env.tool_pos.copy(), env.qpos[:, env.h_qadr].copy()
    a = {"robot": np.full((2, 7), 0.5, np.float32), "human": np.full((2, 10), -0.5, np.float32)}
    obs2 = env.step(a)[0]
    x = feat.key_features_from_obs("hrirobust/ItchScratching-v0", obs["human"], obs2["human"])
    names = feat.key_feature_names("hrirobust/ItchScratching-v0")
    col = {n: i for i, n in enumerate(names)}
    assert len(names) == x.shape[1] == 41
    xyz = [f"tool_pos_{c}" for c in "xyz"]
    assert np.allclose(x[:, [col[n] for n in xyz]], tool0, atol=1e-5)
    assert np.allclose(x[:, [col["vel_" + n] for n in xyz]], env.tool_pos - tool0, atol=1e-5)
    joints = [col["joint_" + j] for j in feat._ITCH_JOINTS]
    assert np.allclose(x[:, joints], q0, atol=1e-5)
    assert np.allclose(x[:, [col["vel_joint_" + j] for j in feat._ITCH_JOINTS]], env.qpos[:, env.h_qadr] - q0, atol=1e-5)
    assert np.abs(env.qpos[:, env.h_qadr] - q0).max() > 0  # the human moved
    assert np.allclose(x[:, [col["force_on_human"], col["force_at_target"]]], obs["human"][:, 32:34])
    assert not any(n.startswith("target") or "minus_target" in n for n in names)


def _random_policies():
    import gymnasium as gym

    from hrirobust.rl.policies import Policy, space_spec

    def pol(obs_dim):
        box = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float64)
        return Policy(space_spec(box), space_spec(gym.spaces.Box(-1.0, 1.0, (2,), np.float32)), (8,))

    torch.manual_seed(0)
    return pol(11), pol(7)


def _pair(tmp_path, name="pairs", env="hrirobust/AssistiveReacher-v0", episodes=8, steps=12, seed=0, **changes):
    """A reacher rollout of two untrained policies with sampled actions (both agents move)."""
    from hrirobust.core.trajectories import save_pair_trajectories
    from hrirobust.rl.pair_rollout import pair_rollout

    robot, human = _random_policies()
    t = pair_rollout(env, robot, human, episodes, np.random.default_rng(seed), max_steps=steps, deterministic=False)
    if changes:
        t = dataclasses.replace(t, **changes)
    save_pair_trajectories(tmp_path / name, t)
    return tmp_path / name, t


def test_reacher_key_features_from_a_rollout(tmp_path):
    _, t = _pair(tmp_path)
    x = feat.key_features(t)
    names = feat.key_feature_names(t.env_id)
    assert x.shape == (int(t.mask.sum()), len(names)) == (8 * 12, 9)
    col = {n: i for i, n in enumerate(names)}
    # fingertip = (fingertip - human) + human equals the robot's own fingertip observation
    tip = t.robot_obs[..., 4:6][t.mask]
    assert np.allclose(x[:, [col["fingertip_x"], col["fingertip_y"]]], tip, atol=1e-5)
    m = nat.make_measure("mmd", 9)
    m.fit(x, x + 0.1)
    fn = feat.state_cost_fn(m, t.env_id)
    flat = t.human_obs.reshape(-1, t.human_obs.shape[-1]), t.human_next_obs.reshape(-1, t.human_obs.shape[-1])
    assert np.allclose(fn(flat[0], None, flat[1], None), m.cost(x))


# --- the verb ---------------------------------------------------------------------------------

def test_rigid_naturalness_verb(tmp_path, cli):
    from hrirobust.core.artifacts import load_artifact

    can, _ = _pair(tmp_path, "can", episodes=8)
    oth, _ = _pair(tmp_path, "oth", episodes=8, seed=1)
    code, out, err = cli("rigid-naturalness", "--canonical", can, "--other", oth, "--method", "kl", "--steps", "50",
                         "--out", tmp_path / "nat", "--format", "json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["method"] == "kl" and doc["baseline"] == "trajectories" and doc["n_features"] == 9
    assert 0 <= doc["naturalness_canonical"] <= 1 and doc["scored_canonical_states"] == 2 * 12
    art = load_artifact(tmp_path / "nat", "rigid-naturalness")
    scores = art.load_npz("scores.npz")
    assert scores["canonical_p"].shape == (24,) and scores["other_p"].shape == (24,)
    assert nat.load_measure(tmp_path / "nat").method == "kl"
    # no --other: a jittered baseline, which every measure tells apart from held-out canonical states
    code, out, err = cli("rigid-naturalness", "--canonical", can, "--method", "mmd", "--baseline-noise", "3",
                         "--out", tmp_path / "nat2", "--format", "json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["baseline"] == "noise" and doc["naturalness_other"] < 0.5


def test_rigid_naturalness_bad_inputs_write_nothing(tmp_path, cli):
    from helpers import one_line_error

    can, t = _pair(tmp_path, "can")
    wrong_env, _ = _pair(tmp_path, "feed", env_id="hrirobust/Feeding-v0")
    wider, _ = _pair(tmp_path, "wider", human_obs=np.concatenate([t.human_obs, t.human_obs], -1),
                     human_next_obs=np.concatenate([t.human_next_obs, t.human_next_obs], -1))
    unknown, _ = _pair(tmp_path, "unknown", env_id="hrirobust/NoSuchTask-v0")
    from hrirobust.core.trajectories import save_trajectories

    save_trajectories(tmp_path / "single", t.for_agent("robot"))
    cases = {
        "wrong kind": (["--canonical", tmp_path / "single"], "pair-trajectories"),
        "other of the wrong kind": (["--canonical", can, "--other", tmp_path / "single"], "--other"),
        "other from another env": (["--canonical", can, "--other", wrong_env], "Feeding"),
        "mismatched features": (["--canonical", can, "--other", wider], "dims"),
        "env without key features": (["--canonical", unknown], "NoSuchTask"),
        "bad method": (["--canonical", can, "--method", "wgan"], "wgan"),
        "bad heldout": (["--canonical", can, "--heldout", "1.5"], "heldout"),
        "bad set": (["--canonical", can, "--set", "measure.lr=-1"], "lr"),
    }
    for why, (args, needle) in cases.items():
        code, _, err = cli("rigid-naturalness", *args, "--out", tmp_path / "out")
        one_line_error(code, err, needle)
        assert not (tmp_path / "out").exists(), why
