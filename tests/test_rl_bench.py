"""`hrirobust bench ppo --quick` runs both trainers and reports the figures the issue asks for."""

from __future__ import annotations

import json
import math

import pytest


@pytest.mark.slow
def test_bench_ppo_quick_json(cli):
    code, out, err = cli("bench", "ppo", "--quick", "--json")
    assert code == 0, err
    row = json.loads(out.strip().splitlines()[-1])
    assert row["ours_fast_update"] is True  # the bench measures the closed-form update path
    assert row["ours_env_steps"] == row["sb3_env_steps"] == row["steps"]
    for key in ("ours_return", "sb3_return", "ours_steps_per_s", "sb3_steps_per_s"):
        assert math.isfinite(row[key]), key
    assert row["return_ok"], row  # ours learns as well as SB3 on the same budget (both runs are seeded)
    assert row["speedup"] > 0 and row["speedup_cpu"] > 0  # timings on a quick budget are too noisy to bound
    # the thread conditions of issue 29 item 3: one thread each, and a busy process holding a core
    for key in ("speedup_1thread", "speedup_1thread_cpu", "speedup_contended", "speedup_contended_cpu"):
        assert row[key] > 0, key
    assert row["free_cores"] >= 1 and row["ours_free_cores"] >= 1 and row["ours_contended_free_cores"] >= 1
    assert row["ours_physics_threads"] >= 1 and row["ours_update_threads"] >= 1
    assert row["load_at_start"] is None or row["load_at_start"] >= 0
    assert row["omp_wait_policy"]


def test_bench_ppo_threads_come_from_the_free_cores(monkeypatch):
    from hrirobust.bench import ppo
    from hrirobust.core import device
    from hrirobust.core.errors import UsageError

    monkeypatch.delenv("HRIROBUST_PHYSICS_THREADS", raising=False)
    monkeypatch.delenv("HRIROBUST_BENCH_THREADS", raising=False)
    assert ppo.bench_threads(3) == (3, 1)  # physics per free core, updates on one thread
    monkeypatch.setattr(device, "free_cores", lambda: 2)
    assert ppo.bench_threads() == (2, 1)
    monkeypatch.setenv("HRIROBUST_PHYSICS_THREADS", "1")
    monkeypatch.setenv("HRIROBUST_BENCH_THREADS", "2")
    assert ppo.bench_threads(4) == (1, 2)  # explicit settings win
    monkeypatch.setenv("HRIROBUST_BENCH_THREADS", "0")
    with pytest.raises(UsageError, match="HRIROBUST_BENCH_THREADS"):
        ppo.bench_threads(4)


@pytest.mark.slow
def test_bench_sac_quick_json(cli):
    code, out, err = cli("bench", "sac", "--quick", "--json")
    assert code == 0, err
    row = json.loads(out.strip().splitlines()[-1])
    assert row["ours_env_steps"] == row["sb3_env_steps"] == row["sb3_same_updates_env_steps"] == row["steps"]
    assert row["ours_gradient_steps"] == row["sb3_same_updates_gradient_steps"] < row["sb3_gradient_steps"]
    for key in ("speedup", "speedup_cpu", "speedup_same_updates", "speedup_same_updates_cpu"):
        assert row[key] > 0, key
    for key in ("ours_return", "sb3_return", "sb3_return_std", "sb3_same_updates_return"):
        assert math.isfinite(row[key]), key


def test_bench_sac_takes_whole_iterations_of_the_preset():
    from hrirobust.bench import sac

    for quick in (True, False):
        cfg = sac.bench_config(quick)
        # both sides must take exactly total_steps: ours in whole iterations, SB3 in whole vector steps
        assert cfg.total_steps % cfg.batch_steps == 0 and cfg.total_steps % cfg.num_envs == 0
        assert cfg.checkpoint_every == 0 and cfg.updates_per_env_step < 1  # SB3's default is 1
