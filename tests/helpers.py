"""Shared test helpers: the one-line error contract, tiny budgets, a tiny population.

Fixtures live in conftest.py (`cli`, `rng`, `workdir`, `tiny_lm`); plain functions and constants
live here, imported as `from helpers import ...` (pytest puts tests/ on the path).
"""

from __future__ import annotations

from pathlib import Path

from hrirobust.ird.loop import DesignConfig


def one_line_error(code: int | None, err: str, *needles: str) -> str:
    """Assert the bad-input contract and return the line.

    Exit 2 (`code=None` skips the check, e.g. for an internal error's 1), exactly one non-blank
    line on stderr, `hrirobust: error: ...`, no traceback, and every needle named in it.
    """
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if code is not None:
        assert code == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith("hrirobust: error: ") and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


# The planner and belief at a few particles and iterations: seconds, not minutes.
TINY_DESIGN = DesignConfig(particles=6, candidates=2, normalizers=3, mcmc_steps=2, plan_iterations=6)


def design_args(cfg: DesignConfig) -> list[str]:
    """The `ird-propose` / `ird-serve` flags that give the design settings of `cfg`."""
    return ["--particles", str(cfg.particles), "--candidates", str(cfg.candidates),
            "--set", f"plan_iterations={cfg.plan_iterations}", "--set", f"normalizers={cfg.normalizers}",
            "--set", f"mcmc_steps={cfg.mcmc_steps}"]


# The CLI runs of ird-propose and ird-serve's setup: fewer particles and planner steps still.
TINY_IRD_ARGS = design_args(DesignConfig(particles=4, candidates=2, normalizers=3, mcmc_steps=2, plan_iterations=3))


def tiny_cooptimize_args(steps: int, n_steps: int, *more: str) -> list[str]:
    """`human-cooptimize` flags for a tiny population: 2 envs, 1 epoch, 8-unit nets, 1 eval episode."""
    return ["--steps", str(steps), "--num-envs", "2", "--set", f"ppo.n_steps={n_steps}", "--set", "ppo.epochs=1",
            *more, "--set", "ppo.hidden=8", "--eval-episodes", "1"]


def make_population(d: Path, spec: str, *args: str) -> Path:
    """Write `spec` to `d/pop.yaml` and co-optimise it (with `args`) into the population `d/pop`."""
    from hrirobust.cli.main import run

    (d / "pop.yaml").write_text(spec)
    assert run(["human-cooptimize", "--population", str(d / "pop.yaml"), *args, "--out", str(d / "pop")]) == 0
    return d / "pop"
