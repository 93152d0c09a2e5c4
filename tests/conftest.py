"""Shared fixtures: a seeded generator, a CLI runner, an isolated working directory, a tiny LLM.

Plain helpers (the one-line error contract, tiny budgets, a tiny population) are in helpers.py.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


@pytest.fixture
def cli(capsys):
    """Run the CLI in-process: returns (exit code, stdout, stderr)."""
    from hrirobust.cli.main import run

    def _run(*args: str):
        capsys.readouterr()
        code = run([str(a) for a in args])
        out = capsys.readouterr()
        return code, out.out, out.err

    return _run


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """An empty working directory `tmp_path/w`, made the current one (recipes run in it)."""
    w = tmp_path / "w"
    w.mkdir()
    monkeypatch.chdir(w)
    return w


@pytest.fixture(scope="session")
def tiny_lm(tmp_path_factory) -> str:
    """A tiny randomly initialised causal LM with a chat template, saved once as a local model folder."""
    from hrirobust.cos.testing import save_tiny_model

    return str(save_tiny_model(tmp_path_factory.mktemp("models") / "tiny"))
