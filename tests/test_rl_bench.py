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
