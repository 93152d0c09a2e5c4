"""human-cooptimize with the PPO log-std ceiling (`--set ppo.max_log_std=...`), on tiny budgets."""

from __future__ import annotations

import pytest
import torch

from hrirobust.core.artifacts import load_artifact
from hrirobust.humans.population import load_population

POP = """
env: hrirobust/ItchScratching-v0
env_kwargs: {max_episode_steps: 20}
penalties: [3.0]
seeds: [0]
itch: {mode: line, per_region: 1, regions: [q3, q4]}
splits: {train: [q3], test: [q4]}
"""
TINY = ("--num-envs", "2", "--set", "ppo.n_steps=20", "--set", "ppo.epochs=1", "--set", "ppo.hidden=16,16",
        "--eval-episodes", "1")


def test_ceiling_reaches_the_base_pair_and_every_member(cli, tmp_path):
    p = tmp_path / "pop.yaml"
    p.write_text(POP)
    code, _, err = cli("human-cooptimize", "--population", p, "--base-steps", "80", "--steps", "40", *TINY,
                       "--set", "ppo.max_log_std=-2", "--set", "ppo.max_log_std_start=-1",
                       "--set", "ppo.max_log_std_frac=0.5", "--out", tmp_path / "pop")
    assert code == 0, err
    art = load_artifact(tmp_path / "pop")
    assert art.config["ppo"]["max_log_std"] == -2.0 and art.config["ppo"]["max_log_std_frac"] == 0.5
    assert float(art.load_tensors("base-robot.safetensors")["log_std"].max()) <= -2.0
    members, _ = load_population(tmp_path / "pop")
    for m in members:
        for agent in ("robot", "human"):
            assert float(m[agent].log_std.detach().max()) <= -2.0, (m["name"], agent)
    # without the key nothing is capped: a fresh policy's log std starts at 0 and stays near it
    code, _, err = cli("human-cooptimize", "--population", p, "--steps", "40", *TINY, "--out", tmp_path / "free")
    assert code == 0, err
    free, _ = load_population(tmp_path / "free")
    assert all(float(m["robot"].log_std.detach().max()) > -0.5 for m in free)


def test_bad_ceiling_is_a_usage_error(cli, tmp_path):
    p = tmp_path / "pop.yaml"
    p.write_text(POP)
    code, _, err = cli("human-cooptimize", "--population", p, "--steps", "40", *TINY,
                       "--set", "ppo.max_log_std_frac=0", "--out", tmp_path / "pop")
    assert code == 2 and "max_log_std_frac" in err
    assert not (tmp_path / "pop").exists()


def test_init_population_fine_tunes_the_same_members(cli, tmp_path):
    p = tmp_path / "pop.yaml"
    p.write_text(POP)
    code, _, err = cli("human-cooptimize", "--population", p, "--steps", "40", *TINY, "--out", tmp_path / "a")
    assert code == 0, err
    code, _, err = cli("human-cooptimize", "--population", p, "--steps", "40", *TINY, "--set", "ppo.lr=1e-9",
                       "--set", "ppo.hidden=8,8", "--set", f"init_population={tmp_path / 'a'}",
                       "--set", "ppo.max_log_std=-3", "--set", "ppo.max_log_std_start=-3", "--out", tmp_path / "b")
    assert code == 0, err
    a, _ = load_population(tmp_path / "a")
    b, _ = load_population(tmp_path / "b")
    assert str(tmp_path / "a") in load_artifact(tmp_path / "b").manifest["inputs"]
    for ma, mb in zip(a, b):
        assert ma["name"] == mb["name"] and mb["metrics"]["train_steps"] == 40
        for agent in ("robot", "human"):
            wa, wb = ma[agent].state_dict(), mb[agent].state_dict()
            assert wa.keys() == wb.keys()  # the init's 16 x 16 networks, not ppo.hidden's 8 x 8
            for k, v in wa.items():
                if k == "log_std":
                    assert float(wb[k].max()) <= -3.0
                elif v.dtype.is_floating_point and "obs_" not in k:
                    assert torch.allclose(wb[k], v, atol=1e-5), (agent, k)


@pytest.mark.parametrize("change, match", [
    (("--seed", "7"), "member 'q3-0-cp3-s0' there has params"),
    (("--base-steps", "40"), "give one of them"),
])
def test_init_population_of_other_people_is_a_usage_error(cli, tmp_path, change, match):
    p = tmp_path / "pop.yaml"
    p.write_text(POP)
    code, _, err = cli("human-cooptimize", "--population", p, "--steps", "40", *TINY, "--out", tmp_path / "a")
    assert code == 0, err
    code, _, err = cli("human-cooptimize", "--population", p, "--steps", "40", *TINY, *change,
                       "--set", f"init_population={tmp_path / 'a'}", "--out", tmp_path / "b")
    assert code == 2 and match in err, err
    assert not (tmp_path / "b").exists()
