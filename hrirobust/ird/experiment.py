"""The simulated-designer experiment of thesis §4.3, written as an "ird-experiment" artifact.

For every mode and method, `design_loop` runs query -> update -> propose with a simulated
designer (or, as a sanity check, an oracle answering w*), and each iteration measures on
M_deploy the relative regret (r_w* - r_w) / (r_w* - r_min) of posterior samples (the authors'
code, rdb-cl `rdb/exps/active_ird.py`, scores samples), of the posterior mean and of the proxy,
their violation counts, the percentile of w* in the belief, and the edge-case ratio r(M_next)
of the next proposal. r_min is the true reward of the plan for -w* in each environment. Seeds
fan out on an executor; statistics pair methods over seeds within a mode.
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
from hrirobust.ird.belief import ParticleBelief
from hrirobust.ird.designer import OracleDesigner, SimulatedDesigner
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
    designer: str = "simulated"
    """"simulated" (eq. 4.1) or "oracle" (answers w* itself: a sanity check)."""
    designer_pool: int = 0
    """Prior weights the simulated designer chooses among (0: the belief's normaliser weights,
    as in rdb-cl, so that the inverse model is exactly the designer's distribution)."""
    designer_beta: float = 0.1
    """Simulated designer rationality is designer_beta / |M|."""
    matched: bool = True
    """The inverse model assumes the simulated designer's beta (design.designer_beta is set to
    designer_beta); false: design.designer_beta as given."""
    joint_draws: bool = True
    """Joint mode: the simulated designer answers each joint query with one independent draw per
    environment so far, and all of them are evidence (rdb-cl `active_ird.py`); false: one."""
    regret_samples: int = 8
    """Posterior samples whose regret is averaged (rdb-cl scores samples, not the mean)."""
    ratio_particles: int = 8
    """Posterior samples (of the regret samples) for the edge-case ratio r(M_next)."""
    ratio_deploy: int = 500
    """Deployment environments for the denominator of r(M_next)."""
    design: DesignConfig = DesignConfig()
    """The belief and the proposals (`--set design.particles=...`)."""

    def __post_init__(self):
        for key, given, known in (("methods", self.methods, METHODS), ("modes", self.modes, MODES)):
            bad = [m for m in given if m not in known]
            if bad or not given:
                raise UsageError(f"config key '{key}': {', '.join(map(repr, bad)) or 'none given'}; "
                                 f"choose from {', '.join(known)}")
        check_positive(self, "seeds", "deploy", "designer_beta", "regret_samples", "ratio_particles",
                       "ratio_deploy")
        check_positive(self, "iterations", "designer_pool", allow_zero=True)
        if self.designer not in ("simulated", "oracle"):
            raise UsageError(f"config key 'designer' = {self.designer!r}; choose simulated or oracle")

    def design_config(self) -> DesignConfig:
        """The belief's settings, with the simulated designer's beta when `matched`."""
        if self.matched:
            return dataclasses.replace(self.design, designer_beta=self.designer_beta)
        return self.design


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
    dcfg = cfg.design_config()
    pcfg = dcfg.planner()
    seed = spawn_seeds(cfg.seed, cfg.seeds)[k]
    base = np.random.default_rng(seed)
    space = dcfg.space()
    w_true = core.true_weights()
    deploy = M_DEPLOY.sample(cfg.deploy, base)
    m0 = M_DEVEL.sample(1, base)
    cache = FeatureSumCache(pcfg)
    r_both = plan_batch(torch.stack([w_true, -w_true]).repeat_interleave(cfg.deploy, 0),
                        deploy.repeat(2, 1), pcfg).feature_sums @ w_true
    r_star, r_min = r_both[:cfg.deploy], r_both[cfg.deploy:]
    sub = slice(0, min(cfg.ratio_deploy, cfg.deploy))  # denominator of r(M_next)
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
    dcfg = cfg.design_config()
    pcfg = dcfg.planner()
    # same designer pool, normaliser and prior particles for every method of a seed
    rng = np.random.default_rng([seed, MODES.index(mode)])
    norm = space.sample_prior(dcfg.normalizers, np.random.default_rng([seed, 11]))
    if cfg.designer == "oracle":
        designer = OracleDesigner(core.TRUE_WEIGHTS, space)
    else:
        designer = SimulatedDesigner(core.TRUE_WEIGHTS, space, cache, np.random.default_rng([seed, 7]),
                                     pool=norm if cfg.designer_pool == 0 else None,
                                     pool_size=cfg.designer_pool or 1, model=dcfg.model(),
                                     draws_per_env=cfg.joint_draws and mode == "joint")
    belief = ParticleBelief.from_prior(space, dcfg.particles, np.random.default_rng([seed, 13]),
                                       **dcfg.belief_options())
    state = DesignState(dcfg, space, belief, space.full(norm), cache, mode)
    state.joint_draws = cfg.joint_draws and mode == "joint" and cfg.designer == "simulated"
    w_star = space.from_full(w_true[None].double())[0]
    rows: list[dict] = []
    clock = [time.perf_counter()]
    samples: dict = {}

    def stamp(row: dict) -> None:  # a row's seconds: its answer, update, regret and next proposal
        now = time.perf_counter()
        row["seconds"] += now - clock[0]
        clock[0] = now

    def answered(state: DesignState, ess: float) -> None:
        proxy_full = weights_tensor(state.history.designs[-1].weights)
        mean_full = space.full(state.belief.mean()[None])[0]
        idx = rng.choice(state.belief.n, size=min(cfg.regret_samples, state.belief.n), replace=False)
        samp_full = space.full(state.belief.particles[idx])
        weights = torch.cat([torch.stack([mean_full.float(), proxy_full.float()]), samp_full.float()])
        reg, vio = _regret_and_violations(weights, deploy, w_true, r_star, r_min, pcfg)
        samples.update(w=samp_full, deploy_regret=reg[2:])
        rows.append({"mode": mode, "method": method, "seed": k, "iteration": len(rows),
                     "regret_samples": float(reg[2:].mean()), "regret_mean": float(reg[0].mean()),
                     "regret_proxy": float(reg[1].mean()),
                     "violations_samples": float(vio[2:].mean()), "violations_mean": float(vio[0].mean()),
                     "violations_proxy": float(vio[1].mean()),
                     "w_star_percentile": state.belief.percentile(w_star),
                     "ess": ess, "ratio_next": float("nan"), "difficulty_next": float("nan"),
                     **{f"w_mean_{n}": float(v) for n, v in zip(space.names, state.belief.mean())},
                     "seconds": 0.0})
        stamp(rows[-1])

    def proposed(prop: Proposal) -> None:
        nxt = prop.env[None]
        rows[-1]["ratio_next"] = _edge_case_ratio(samples["w"][:cfg.ratio_particles], nxt,
                                                  samples["deploy_regret"][:cfg.ratio_particles, sub],
                                                  w_true, pcfg)
        rows[-1]["difficulty_next"] = float(core.difficulty(nxt)[0])
        stamp(rows[-1])

    design_loop(designer, state, method, rng, cfg.iterations + 1, first_env=m0[0],
                on_proposal=proposed, on_answer=answered)
    return rows


def _edge_case_ratio(w, nxt, deploy_regret, w_true, pcfg) -> float:
    """r(M_next): mean regret of posterior samples w (n, 6) on M_next over their mean regret on
    the deployment environments (deploy_regret (n, d), already measured)."""
    weights = torch.cat([torch.stack([w_true, -w_true]), w.float()])
    r = plan_batch(weights, nxt.repeat(weights.shape[0], 1), pcfg).feature_sums @ w_true
    regret = (r[0] - r[2:]) / (r[0] - r[1]).clamp(min=1e-6)
    return float(regret.mean() / deploy_regret.mean().clamp(min=1e-9))


def run_experiment(cfg: ExperimentConfig, executor: str = "local", jobs: int = 1,
                   address: str | None = None, partial: str | None = None,
                   done: dict[int, list[dict]] | None = None) -> list[dict]:
    """Rows (one per mode, method, seed, iteration), seeds fanned out on the executor; seeds in
    `done` (seed number -> its rows, from a run cut short) are not run again."""
    done = done or {}
    todo = [k for k in range(cfg.seeds) if k not in done]
    parts = dict(zip(todo, parallel_map(run_seed, [(cfg, k, partial) for k in todo],
                                        executor=executor, jobs=jobs, address=address)))
    parts.update({k: v for k, v in done.items() if k < cfg.seeds})
    return [r for k in sorted(parts) for r in parts[k]]


def _fingerprint(cfg: ExperimentConfig) -> str:
    """What a seed's rows depend on: the config without the number of seeds (seed k's own seed
    is the k-th child of the root seed however many are spawned)."""
    d = dataclasses.asdict(cfg)
    d.pop("seeds")
    # the inference options added later (issue 31) leave the record as it was at their defaults,
    # so a run cut short before them still resumes
    default = DesignConfig()
    for key in _LATER_DESIGN_KEYS:
        if key in d["design"] and d["design"][key] == getattr(default, key):
            d["design"].pop(key)
    return json.dumps(d, sort_keys=True, default=str)


_LATER_DESIGN_KEYS = ("inference", "mcmc_chains", "mcmc_warmup", "mcmc_proposal_var", "mcmc_decay",
                      "mcmc_thin", "mcmc_init", "entropy", "entropy_bins")


def resume_partial(partial: Path, cfg: ExperimentConfig) -> dict[int, list[dict]]:
    """Seeds finished by an earlier run of the same config into `partial` (seed number -> rows).

    The directory records the config it belongs to (`config.json`); files of another config, of
    an unfinished seed or without a record are removed (the toolkit wrote them), so the seeds
    they belong to run again.
    """
    partial.mkdir(parents=True, exist_ok=True)
    record, fp = partial / "config.json", _fingerprint(cfg)
    same = record.exists() and record.read_text(encoding="utf-8") == fp
    expected = {(m, a) for m in cfg.modes for a in cfg.methods}
    per_run = cfg.iterations + 1
    done: dict[int, list[dict]] = {}
    for f in sorted(partial.glob("seed*.jsonl")):
        rows = []
        if same:
            try:
                rows = [json.loads(line) for line in f.read_text(encoding="utf-8").splitlines() if line.strip()]
            except (json.JSONDecodeError, UnicodeDecodeError, RecursionError):
                rows = []
        runs = {(r.get("mode"), r.get("method")) for r in rows}
        k = f.stem[len("seed"):]
        if rows and k.isdigit() and runs == expected and len(rows) == len(expected) * per_run:
            done[int(k)] = rows
        else:
            f.unlink()
    tmp = record.with_suffix(".tmp")
    tmp.write_text(fp, encoding="utf-8")
    os.replace(tmp, record)
    return done


def write_experiment(out: str | os.PathLike, cfg: ExperimentConfig, executor: str = "local",
                     jobs: int = 1, address: str | None = None) -> tuple[list[dict], list[dict], float]:
    """Run the experiment and write it as an ird-experiment artifact at `out`.

    Files: results.csv (every row), summary.csv and summary.md (final-iteration regret),
    tests.csv (infogain against each baseline, with two or more seeds) and regret.png (the
    shape of Fig. 4.4). Rows of finished runs wait in `.OUT.partial/` until the artifact is
    written; run again with the same config after a kill, it resumes: seeds finished there are
    kept (`resume_partial`), the others run. Returns the summary table, the tests and the
    seconds taken (of this run).
    """
    from hrirobust.ird.plots import plot_experiment

    out = Path(out)
    partial = out.parent / f".{out.name}.partial"
    done = resume_partial(partial, cfg)
    t0 = time.perf_counter()
    rows = run_experiment(cfg, executor=executor, jobs=jobs, address=address, partial=str(partial), done=done)
    seconds = time.perf_counter() - t0
    table, tests = summarise(rows)
    with write_artifact(out, KIND, SCHEMA, config=cfg) as w:
        w.save_csv(rows, "results.csv")
        w.save_csv(table, "summary.csv")
        if tests:
            w.save_csv(tests, "tests.csv")
        w.save_text(summary_markdown(table, tests), "summary.md")
        plot_experiment(rows, w.file("regret.png"))
        w.metrics.update({"seconds": seconds, "runs": len({(r["mode"], r["method"], r["seed"]) for r in rows}),
                          "resumed_seeds": sorted(k for k in done if k < cfg.seeds)})
    shutil.rmtree(partial, ignore_errors=True)
    return table, tests, seconds


# --- statistics --------------------------------------------------------------------------


def sign_flip_test(diff: np.ndarray, draws: int = 20000, seed: int = 0) -> float:
    """One-sided paired permutation p-value for mean(diff) < 0: exact over all 2^n sign flips
    for n <= 16, else Monte Carlo over `draws` random flips (with the observed one counted)."""
    diff = np.asarray(diff, dtype=float)
    n = len(diff)
    if n == 0:
        return float("nan")
    if n <= 16:
        signs = ((np.arange(2 ** n)[:, None] >> np.arange(n)) & 1) * 2 - 1  # (2^n, n)
        means = (signs * np.abs(diff)).mean(1)
        return float((means <= diff.mean() + 1e-12).mean())
    signs = np.random.default_rng(seed).choice([-1.0, 1.0], size=(draws, n))
    means = (signs * np.abs(diff)).mean(1)
    return float(((means <= diff.mean() + 1e-12).sum() + 1) / (draws + 1))


def paired_t(diff: np.ndarray) -> float:
    """Paired t statistic of the differences (negative: the first method lower)."""
    diff = np.asarray(diff, float)
    if len(diff) < 2:
        return float("nan")
    return float(diff.mean() / max(diff.std(ddof=1) / np.sqrt(len(diff)), 1e-300))


def summarise(rows: list[dict], iteration: int | None = None,
              metric: str = "regret_samples") -> tuple[list[dict], list[dict]]:
    """Final-iteration regret per mode and method, and paired tests of infogain against the
    others per mode (pairs: the seeds, which share the initial environment, deployment set,
    normaliser and prior particles). Modes are never pooled: a seed's two modes share those
    too, so their pairs are not independent."""
    if not rows:
        return [], []
    last = iteration if iteration is not None else max(r["iteration"] for r in rows)
    fin = [r for r in rows if r["iteration"] == last]
    table, tests = [], []
    modes = sorted({r["mode"] for r in fin})
    methods = [m for m in METHODS if any(r["method"] == m for r in fin)]

    def stat(vals, f):
        return float(f(vals)) if len(vals) else float("nan")

    for mode in modes:
        by = {m: {r["seed"]: r for r in fin if r["mode"] == mode and r["method"] == m} for m in methods}
        for m in methods:
            runs = list(by[m].values())
            vals = np.array([r[metric] for r in runs])
            first = np.array([r[metric] for r in rows if r["mode"] == mode and r["method"] == m
                              and r["iteration"] == 0])
            ratio = np.array([r["ratio_next"] for r in rows if r["method"] == m and r["mode"] == mode
                              and r["ratio_next"] == r["ratio_next"]])
            table.append({"mode": mode, "method": m, "iteration": last, "n": len(vals),
                          metric: stat(vals, np.mean),
                          f"{metric}_sd": float(vals.std(ddof=1)) if len(vals) > 1 else float("nan"),
                          f"{metric}_first": stat(first, np.mean),
                          "regret_mean": stat(np.array([r["regret_mean"] for r in runs]), np.mean),
                          "regret_proxy": stat(np.array([r["regret_proxy"] for r in runs]), np.mean),
                          "violations_samples": stat(np.array([r["violations_samples"] for r in runs]), np.mean),
                          "w_star_percentile": stat(np.array([r["w_star_percentile"] for r in runs]), np.mean),
                          "ratio_next_median": stat(ratio, np.median)})
        if "infogain" in by:
            for other in [m for m in methods if m != "infogain"]:
                keys = sorted(set(by["infogain"]) & set(by[other]))
                if len(keys) < 2:
                    continue
                for key_metric in (metric, "regret_mean"):
                    a = np.array([by["infogain"][key][key_metric] for key in keys])
                    b = np.array([by[other][key][key_metric] for key in keys])
                    tests.append({"mode": mode, "metric": key_metric, "comparison": f"infogain < {other}",
                                  "n_pairs": len(keys), "mean_diff": float((a - b).mean()),
                                  "wins": int((a < b).sum()), "p_sign_flip": sign_flip_test(a - b),
                                  "paired_t": paired_t(a - b)})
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

    return ("## Final relative regret of posterior samples (mean over seeds)\n\n" + md(table)
            + "\n## Information gain against the baselines (paired over seeds, per mode, one-sided)\n\n"
            + md(tests))
