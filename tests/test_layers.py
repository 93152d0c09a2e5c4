"""The layer contract of docs/ARCHITECTURE.md (import-linter, configured in pyproject.toml)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")


def _lint(root: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run([str(LINT), "--config", str(root / "pyproject.toml"), "--no-cache"], cwd=root, env=env,
                          capture_output=True, text=True, timeout=300)


def test_layers_hold():
    r = _lint(ROOT)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "BROKEN" not in r.stdout


def test_a_wrong_import_breaks_the_contract(tmp_path):
    shutil.copytree(ROOT / "hrirobust", tmp_path / "hrirobust", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    bad = tmp_path / "hrirobust" / "envs" / "_wrong.py"
    bad.write_text("from hrirobust.rl import policies  # envs must not import rl\n")
    r = _lint(tmp_path)
    assert r.returncode != 0
    assert "hrirobust.envs is not allowed to import hrirobust.rl" in r.stdout
    assert "hrirobust.envs._wrong -> hrirobust.rl.policies" in r.stdout
