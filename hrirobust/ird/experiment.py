"""The simulated-designer experiment of thesis §4.3, written as an "ird-experiment" artifact.

For every mode and method, `design_loop` runs query -> update -> propose with a simulated
designer, and each iteration measures on M_deploy the relative regret
(r_w* - r_w) / (r_w* - r_min) of the posterior mean and of the proxy, their violation counts,
and the edge-case ratio r(M_next) of the next proposal. Seeds fan out on an executor.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
import torch

from hrirobust.core.artifacts import write_artifact
from hrirobust.core.config import check_positive
from hrirobust.core.errors import UsageError
from hrirobust.core.executors import parallel_map
from hrirobust.core.rng import spawn_seeds
from hrirobust.envs.driving import core
from hrirobust.envs.driving.distributions import M_DEPLOY, M_DEVEL
from hrirobust.ird.acquisition import METHODS, MODES
from hrirobust.ird.belief import ParticleBelief, WeightSpace
from hrirobust.ird.designer import SimulatedDesigner
from hrirobust.ird.loop import DesignConfig, DesignState, Proposal, design_loop, weights_tensor
from hrirobust.ird.planner import FeatureSumCache, PlannerConfig, plan_batch

KIND = "ird-experiment"
SCHEMA = 1


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    methods: tuple[str, ...] = METHODS
    """Acquisition functions compared."""
    modes: tuple[str, ...] = MODES
    """Design modes run."""
    iterations: int = 9
    """Proposed environments after the initial one."""
    seeds: int = 5
    """Independent repetitions (initial environment, deployment set, designer noise)."""
    seed: int = 0
    """Root seed."""
    deploy: int = 500
    """Deployment environments from M_deploy for evaluation."""
    designer_pool: int = 256
    """Prior weights the simulated designer chooses its proxy among."""
    designer_beta: float = 0.1
    """Simulated designer rationality is designer_beta / |M|."""
    ratio_particles: int = 8
    """Posterior samples for the edge-case ratio r(M_next)."""
    ratio_deploy: int = 50
    """Deployment environments for the denominator of r(M_next)."""
    design: DesignConfig = DesignConfig()
    """The belief and the proposals (`--set design.particles=...`)."""

    def __post_init__(self):
        for key, given, known in (("methods", self.methods, METHODS), ("modes", self.modes, MODES)):
            bad = [m for m in given if m not in known]
            if bad or not given:
                raise UsageError(f"config key '{key}': {', '.join(map(repr, bad)) or 'none given'}; "
                                 f"choose from {', '.join(known)}")
        check_positive(self, "seeds", "deploy", "designer_pool", "designer_beta", "ratio_particles",
                       "ratio_deploy")
        check_positive(self, "iterations", allow_zero=True)


def _regret_and_violations(weights_full: torch.Tensor, envs: torch.Tensor, w_true: torch.Tensor,
                           r_star: torch.Tensor, r_min: torch.Tensor, pcfg: PlannerConfig):
    """Per-env relative regret (m, n) and violation counts (m, n) of m weight vectors (m, 6)
    on n environments, planned as one batch."""
    m, n = weights_full.shape[0], envs.shape[0]
    plan = plan_batch(weights_full.repeat_interleave(n, 0), envs.repeat(m, 1), pcfg)
    r = (plan.feature_sums @ w_true).reshape(m, n)
    regret = (r_star - r) / (r_star - r_min).clamp(min=1e-6)
    return regret, plan.violations().sum((1, 2)).float().reshape(m, n)


def run_seed(args: tuple[ExperimentConfig, int, str | None]) -> list[dict]:
    """Every mode x method for seed number `args[1]`; module-level for process pools.

    Rows are also appended to `args[2]/seed{k}.jsonl` (when given) as each run completes, so
    a run cut short keeps what it finished.
    """
    cfg, k, partial = args
    dcfg = cfg.design
    pcfg = dcfg.planner()
    seed = spawn_seeds(cfg.seed, cfg.seeds)[k]
    base = np.random.default_rng(seed)
    space = WeightSpace(core.FEATURES, dcfg.log_max)
    w_true = core.true_weights()
    deploy = M_DEPLOY.sample(cfg.deploy, base)
    m0 = M_DEVEL.sample(1, base)
    cache = FeatureSumCache(pcfg)
    r_both = plan_batch(torch.stack([w_true, -w_true]).repeat_interleave(cfg.deploy, 0),
                        deploy.repeat(2, 1), pcfg).feature_sums @ w_true
    r_star, r_min = r_both[:cfg.deploy], r_both[cfg.deploy:]
    sub = slice(0, min(cfg.ratio_deploy, cfg.deploy))
    rows: list[dict] = []
    for mode in cfg.modes:
        for method in cfg.methods:
            run_rows = _run_one(cfg, mode, method, k, seed, space, w_true, deploy, m0, cache,
                                r_star, r_min, sub)
            rows.extend(run_rows)
            if partial:
                with open(Path(partial) / f"seed{k}.jsonl", "a", encoding="utf-8") as f:
                    for r in run_rows:
                        f.write(json.dumps(r) + "\n")
    return rows


def _run_one(cfg, mode, method, k, seed, space, w_true, deploy, m0, cache, r_star, r_min, sub):
    """One design run: iteration 0 answers on m0, then `cfg.iterations` proposals."""
    dcfg = cfg.design
    pcfg = dcfg.planner()
    # same designer pool, normaliser and prior particles for every method of a seed
    rng = np.random.default_rng([seed, MODES.index(mode)])
    designer = SimulatedDesigner(core.TRUE_WEIGHTS, space, cache, np.random.default_rng([seed, 7]),
                                 pool_size=cfg.designer_pool, beta_scale=cfg.designer_beta)
    norm_full = space.full(space.sample_prior(dcfg.normalizers, np.random.default_rng([seed, 11])))
    belief = ParticleBelief.from_prior(space, dcfg.particles, np.random.default_rng([seed, 13]),
                                       mcmc_steps=dcfg.mcmc_steps)
    state = DesignState(dcfg, space, belief, norm_full, cache, mode)
    rows: list[dict] = []
    clock = [time.perf_counter()]

    def stamp(row: dict) -> None:  # a row's seconds: its answer, update, regret and next proposal
        now = time.perf_counter()
        row["seconds"] += now - clock[0]
        clock[0] = now

    def answered(state: DesignState, ess: float) -> None:
        proxy_full = weights_tensor(state.history.designs[-1].weights)
        mean_full = space.full(state.belief.mean()[None])[0]
        (reg_mean, reg_proxy), (vio_mean, vio_proxy) = _regret_and_violations(
            torch.stack([mean_full, proxy_full]), deploy, w_true, r_star, r_min, pcfg)
        rows.append({"mode": mode, "method": method, "seed": k, "iteration": len(rows),
                     "regret_mean": float(reg_mean.mean()), "regret_proxy": float(reg_proxy.mean()),
                     "violations_mean": float(vio_mean.mean()), "violations_proxy": float(vio_proxy.mean()),
                     "ess": ess, "ratio_next": float("nan"), "difficulty_next": float("nan"),
                     **{f"w_mean_{n}": float(v) for n, v in zip(space.names, state.belief.mean())},
                     "seconds": 0.0})
        stamp(rows[-1])

    def proposed(prop: Proposal) -> None:
        nxt = prop.env[None]
        rows[-1]["ratio_next"] = _edge_case_ratio(state.belief, nxt, deploy[sub], w_true, r_star[sub],
                                                  r_min[sub], cfg.ratio_particles, rng, pcfg)
        rows[-1]["difficulty_next"] = float(core.difficulty(nxt)[0])
        stamp(rows[-1])

    design_loop(designer, state, method, rng, cfg.iterations + 1, first_env=m0[0],
                on_proposal=proposed, on_answer=answered)
    return rows


def _edge_case_ratio(belief, nxt, deploy, w_true, r_star, r_min, n, rng, pcfg) -> float:
    """r(M_next): mean regret of posterior samples on M_next over their mean regret on deploy."""
    idx = rng.choice(belief.n, size=min(n, belief.n), replace=False)
    w = belief.space.full(belief.particles[idx])  # (n, 6)
    both = torch.cat([nxt, deploy])  # (1 + d, 8)
    # one batch: w* and -w* on M_next (its r* and r_min), then every sample on every env
    weights = torch.cat([torch.stack([w_true, -w_true]), w.repeat_interleave(both.shape[0], 0)])
    envs = torch.cat([nxt.repeat(2, 1), both.repeat(w.shape[0], 1)])
    r_all = plan_batch(weights, envs, pcfg).feature_sums @ w_true
    r_next, r = r_all[:2], r_all[2:].reshape(w.shape[0], -1)
    rs = torch.cat([r_next[:1], r_star])
    rm = torch.cat([r_next[1:], r_min])
    regret = (rs - r) / (rs - rm).clamp(min=1e-6)
    return float(regret[:, 0].mean() / regret[:, 1:].mean().clamp(min=1e-9))


def run_experiment(cfg: ExperimentConfig, executor: str = "local", jobs: int = 1,
                   address: str | None = None, partial: str | None = None) -> list[dict]:
    """Rows (one per mode, method, seed, iteration), seeds fanned out on the executor."""
    rows = parallel_map(run_seed, [(cfg, k, partial) for k in range(cfg.seeds)],
                        executor=executor, jobs=jobs, address=address)
    return [r for part in rows for r in part]


def write_experiment(out: str | os.PathLike, cfg: ExperimentConfig, executor: str = "local",
                     jobs: int = 1, address: str | None = None) -> tuple[list[dict], list[dict], float]:
    """Run the experiment and write it as an ird-experiment artifact at `out`.

    Files: results.csv (every row), summary.csv and summary.md (final-iteration regret),
    tests.csv (infogain against each baseline, with two or more seeds) and regret.png (the
    shape of Fig. 4.4). Rows of finished runs wait in `.OUT.partial/` until the artifact is
    written. Returns the summary table, the tests and the seconds taken.
    """
    from hrirobust.ird.plots import plot_experiment

    out = Path(out)
    partial = out.parent / f".{out.name}.partial"
    partial.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows = run_experiment(cfg, executor=executor, jobs=jobs, address=address, partial=str(partial))
    seconds = time.perf_counter() - t0
    table, tests = summarise(rows)
    with write_artifact(out, KIND, SCHEMA, config=cfg) as w:
        w.save_csv(rows, "results.csv")
        w.save_csv(table, "summary.csv")
        if tests:
            w.save_csv(tests, "tests.csv")
        w.save_text(summary_markdown(table, tests), "summary.md")
        plot_experiment(rows, w.file("regret.png"))
        w.metrics.update({"seconds": seconds, "runs": len({(r["mode"], r["method"], r["seed"]) for r in rows})})
    shutil.rmtree(partial, ignore_errors=True)
    return table, tests, seconds


# --- statistics --------------------------------------------------------------------------


def sign_flip_test(diff: np.ndarray) -> float:
    """One-sided exact paired permutation p-value for mean(diff) < 0 (all sign flips)."""
    diff = np.asarray(diff, dtype=float)
    n = len(diff)
    if n == 0:
        return float("nan")
    signs = np.array(np.meshgrid(*[[-1, 1]] * n)).reshape(n, -1).T  # (2^n, n)
    means = (signs * np.abs(diff)).mean(1)
    return float((means <= diff.mean() + 1e-12).mean())


def welch_t(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    return float((a.mean() - b.mean()) / np.sqrt(max(va + vb, 1e-300)))


def summarise(rows: list[dict], iteration: int | None = None) -> tuple[list[dict], list[dict]]:
    """Final-iteration regret per mode and method, and tests of infogain against the others
    (paired over seeds: one-sided sign-flip permutation p-value, and Welch's t)."""
    if not rows:
        return [], []
    last = iteration if iteration is not None else max(r["iteration"] for r in rows)
    fin = [r for r in rows if r["iteration"] == last]
    table, tests = [], []
    modes = sorted({r["mode"] for r in fin})
    methods = [m for m in METHODS if any(r["method"] == m for r in fin)]
    for mode in modes + ["both"]:
        sel = [r for r in fin if mode == "both" or r["mode"] == mode]
        by = {m: {(r["mode"], r["seed"]): r for r in sel if r["method"] == m} for m in methods}
        for m in methods:
            vals = np.array([r["regret_mean"] for r in by[m].values()])
            proxy = np.array([r["regret_proxy"] for r in by[m].values()])
            vio = np.array([r["violations_mean"] for r in by[m].values()])
            ratio = np.array([r["ratio_next"] for r in rows if r["method"] == m and
                              (mode == "both" or r["mode"] == mode) and r["ratio_next"] == r["ratio_next"]])
            table.append({"mode": mode, "method": m, "iteration": last, "n": len(vals),
                          "regret_mean": float(vals.mean()) if len(vals) else float("nan"),
                          "regret_mean_sd": float(vals.std(ddof=1)) if len(vals) > 1 else float("nan"),
                          "regret_proxy": float(proxy.mean()) if len(proxy) else float("nan"),
                          "violations_mean": float(vio.mean()) if len(vio) else float("nan"),
                          "ratio_next_median": float(np.median(ratio)) if len(ratio) else float("nan")})
        if "infogain" in by:
            for other in [m for m in methods if m != "infogain"]:
                keys = sorted(set(by["infogain"]) & set(by[other]))
                if len(keys) < 2:
                    continue
                a = np.array([by["infogain"][key]["regret_mean"] for key in keys])
                b = np.array([by[other][key]["regret_mean"] for key in keys])
                tests.append({"mode": mode, "comparison": f"infogain < {other}", "n_pairs": len(keys),
                              "mean_diff": float((a - b).mean()), "wins": int((a < b).sum()),
                              "p_sign_flip": sign_flip_test(a - b), "welch_t": welch_t(a, b)})
    return table, tests


def summary_markdown(table: list[dict], tests: list[dict]) -> str:
    """The summary and the tests as markdown tables."""
    def fmt(v):
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    def md(rows):
        if not rows:
            return "(none)\n"
        cols = list(rows[0])
        lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        lines += ["| " + " | ".join(fmt(r[c]) for c in cols) + " |" for r in rows]
        return "\n".join(lines) + "\n"

    return ("## Final relative regret of the posterior mean (mean over seeds)\n\n" + md(table)
            + "\n## Information gain against the baselines (paired over seeds, one-sided)\n\n" + md(tests))
