"""`hrirobust bench ppo --quick` runs both trainers and reports the figures the issue asks for."""

from __future__ import annotations

import json

import pytest


@pytest.mark.slow
def test_bench_ppo_quick_json(cli):
    code, out, err = cli("bench", "ppo", "--quick", "--json")
    assert code == 0, err
    row = json.loads(out.strip().splitlines()[-1])
    for key in ("ours_steps_per_s", "sb3_steps_per_s", "speedup", "ours_return", "sb3_return"):
        assert key in row
    assert row["ours_env_steps"] == row["sb3_env_steps"] == row["steps"]
    assert row["speedup"] > 0
