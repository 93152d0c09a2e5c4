"""The simulated-designer experiment of thesis §4.3, written as an "ird-experiment" artifact.

For every mode and method, `design_loop` runs query -> update -> propose with a simulated
designer (or, as a sanity check, an oracle answering w*), and each iteration measures on
M_deploy the relative regret (r_w* - r_w) / (r_w* - r_min) of posterior samples (the authors'
code, rdb-cl `rdb/exps/active_ird.py`, scores samples), of the posterior mean and of the proxy,
their violation counts, the percentile of w* in the belief, and the edge-case ratio r(M_next)
of the next proposal. r_min is the true reward of the plan for -w* in each environment. Seeds
fan out on an executor; statistics pair methods over repetitions (initial environment, seed)
within a mode.

One concern, over ~450 lines: that experiment (its runs, statistics, report and artifact); the
loop it measures is `ird.loop`, the designer `ird.designer`.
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
from hrirobust.core.stats import EXACT_SIGN_FLIP_MAX, sign_flip_test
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
    initial_envs: int = 1
    """Initial environments crossed with the seeds (thesis §4.3: six x five seeds = 30
    repetitions). 1: each seed draws its own initial environment from its stream (the earlier
    protocol, unchanged); 2 or more: environment e is drawn once from its own stream and shared
    by every seed and method, and repetition (e, seed) draws its deployment set, normaliser,
    prior particles and designer noise from its own stream."""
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
        check_positive(self, "seeds", "initial_envs", "deploy", "designer_beta", "regret_samples", "ratio_particles",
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


INITIAL_ENV_KEY = 2 ** 32 - 1
"""Spawn key of the initial environments' streams (seed k's stream is child k of the root)."""


def initial_env(root: int, e: int) -> torch.Tensor:
    """Initial environment number e (1, 8) of the crossed protocol, from its own stream: the
    same whatever the seeds, methods, modes or number of environments."""
    rng = np.random.default_rng(np.random.SeedSequence(root, spawn_key=(INITIAL_ENV_KEY, e)))
    return M_DEVEL.sample(1, rng)


def repetition_seed(cfg: ExperimentConfig, e: int, k: int) -> int:
    """Repetition (e, k)'s own seed: with one initial environment, seed k's (the k-th child of
    the root seed, as before initial environments existed); with several, child e of seed k's
    sequence, so that no two repetitions share a deployment set, normaliser, prior particles or
    designer noise."""
    if cfg.initial_envs == 1:
        return spawn_seeds(cfg.seed, k + 1)[k]
    return int(np.random.SeedSequence(cfg.seed, spawn_key=(k, e)).generate_state(1)[0])


def partial_name(e: int, k: int, cfg: ExperimentConfig) -> str:
    """The file of repetition (e, k) in `.OUT.partial/`: seedK.jsonl with one initial
    environment (as before), envE-seedK.jsonl with several."""
    return f"seed{k}.jsonl" if cfg.initial_envs == 1 else f"env{e}-seed{k}.jsonl"


def repetitions(cfg: ExperimentConfig) -> list[tuple[int, int]]:
    """Every (initial environment, seed) of the config, environments outer."""
    return [(e, k) for e in range(cfg.initial_envs) for k in range(cfg.seeds)]


def run_seed(args: tuple[ExperimentConfig, int | tuple[int, int], str | None]) -> list[dict]:
    """Every mode x method for repetition `args[1]` ((initial environment, seed) or, with one
    initial environment, the seed number); module-level for process pools.

    Rows are also appended to `args[2]/` + `partial_name` (when given) as each run completes,
    so a run cut short keeps what it finished.
    """
    cfg, rep, partial = args
    e, k = rep if isinstance(rep, tuple) else (0, rep)
    dcfg = cfg.design_config()
    pcfg = dcfg.planner()
    seed = repetition_seed(cfg, e, k)
    base = np.random.default_rng(seed)
    space = dcfg.space()
    w_true = core.true_weights()
    deploy = M_DEPLOY.sample(cfg.deploy, base)
    m0 = M_DEVEL.sample(1, base) if cfg.initial_envs == 1 else initial_env(cfg.seed, e)
    cache = FeatureSumCache(pcfg)
    r_both = plan_batch(torch.stack([w_true, -w_true]).repeat_interleave(cfg.deploy, 0),
                        deploy.repeat(2, 1), pcfg).feature_sums @ w_true
    r_star, r_min = r_both[:cfg.deploy], r_both[cfg.deploy:]
    sub = slice(0, min(cfg.ratio_deploy, cfg.deploy))  # denominator of r(M_next)
    rows: list[dict] = []
    for mode in cfg.modes:
        for method in cfg.methods:
            run_rows = _run_one(cfg, mode, method, (e, k), seed, space, w_true, deploy, m0, cache,
                                r_star, r_min, sub)
            rows.extend(run_rows)
            if partial:
                with open(Path(partial) / partial_name(e, k, cfg), "a", encoding="utf-8") as f:
                    for r in run_rows:
                        f.write(json.dumps(r) + "\n")
    return rows


def _run_one(cfg, mode, method, rep, seed, space, w_true, deploy, m0, cache, r_star, r_min, sub):
    """One design run: iteration 0 answers on m0, then `cfg.iterations` proposals; `rep` is
    the repetition (initial environment, seed number) its rows name."""
    e, k = rep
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
        rows.append({"mode": mode, "method": method, "seed": k, "initial_env": e, "iteration": len(rows),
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


def rep_key(cfg: ExperimentConfig, e: int, k: int) -> int | tuple[int, int]:
    """How a repetition is named to `run_seed` and in `resume_partial`'s answer: the seed
    number with one initial environment (as before), (initial environment, seed) with several."""
    return k if cfg.initial_envs == 1 else (e, k)


def run_experiment(cfg: ExperimentConfig, executor: str = "local", jobs: int = 1,
                   address: str | None = None, partial: str | None = None,
                   done: dict | None = None) -> list[dict]:
    """Rows (one per mode, method, repetition, iteration), repetitions (initial environment,
    seed) fanned out on the executor; repetitions in `done` (`rep_key` -> its rows, from a run
    cut short) are not run again."""
    done = done or {}
    wanted = [rep_key(cfg, e, k) for e, k in repetitions(cfg)]
    todo = [r for r in wanted if r not in done]
    parts = dict(zip(todo, parallel_map(run_seed, [(cfg, r, partial) for r in todo],
                                        executor=executor, jobs=jobs, address=address)))
    parts.update({r: v for r, v in done.items() if r in wanted})
    return [row for r in wanted for row in parts[r]]


def _fingerprint(cfg: ExperimentConfig) -> str:
    """What a repetition's rows depend on: the config without the numbers of seeds and of
    initial environments (repetition (e, k)'s streams are the same however many are run), but
    with whether the initial environments are shared (2 or more) or each seed's own (1)."""
    d = dataclasses.asdict(cfg)
    d.pop("seeds")
    if d.pop("initial_envs") > 1:  # absent at 1, so a record written before the key matches
        d["initial_envs_shared"] = True
    # the inference options added later (issue 31) leave the record as it was at their defaults,
    # so a run cut short before them still resumes
    default = DesignConfig()
    for key in _LATER_DESIGN_KEYS:
        if key in d["design"] and d["design"][key] == getattr(default, key):
            d["design"].pop(key)
    return json.dumps(d, sort_keys=True, default=str)


_LATER_DESIGN_KEYS = ("inference", "mcmc_chains", "mcmc_warmup", "mcmc_proposal_var", "mcmc_decay",
                      "mcmc_thin", "mcmc_init", "entropy", "entropy_bins")


def _partial_rep(name: str, cfg: ExperimentConfig) -> tuple[int, int] | None:
    """The repetition (e, k) a partial file of this config's naming holds, else None."""
    stem = name[:-len(".jsonl")] if name.endswith(".jsonl") else ""
    if cfg.initial_envs == 1:
        k = stem[len("seed"):] if stem.startswith("seed") else ""
        return (0, int(k)) if k.isdigit() else None
    env, _, seed = stem.partition("-seed")
    e = env[len("env"):] if env.startswith("env") else ""
    return (int(e), int(seed)) if e.isdigit() and seed.isdigit() else None


def resume_partial(partial: Path, cfg: ExperimentConfig) -> dict:
    """Repetitions finished by an earlier run of the same config into `partial` (`rep_key` ->
    rows: seed number -> rows with one initial environment, (e, k) -> rows with several).

    The directory records the config it belongs to (`config.json`); files of another config, of
    an unfinished repetition or without a record are removed (the toolkit wrote them), so the
    repetitions they belong to run again.
    """
    partial.mkdir(parents=True, exist_ok=True)
    record, fp = partial / "config.json", _fingerprint(cfg)
    same = record.exists() and record.read_text(encoding="utf-8") == fp
    expected = {(m, a) for m in cfg.modes for a in cfg.methods}
    per_run = cfg.iterations + 1
    done: dict = {}
    for f in sorted(partial.glob("*.jsonl")):
        rows, rep = [], _partial_rep(f.name, cfg)
        if same and rep is not None:
            try:
                rows = [json.loads(line) for line in f.read_text(encoding="utf-8").splitlines() if line.strip()]
            except (json.JSONDecodeError, UnicodeDecodeError, RecursionError):
                rows = []
        runs = {(r.get("mode"), r.get("method")) for r in rows if isinstance(r, dict)}
        if rows and runs == expected and len(rows) == len(expected) * per_run:
            done[rep_key(cfg, *rep)] = [_with_initial_env(r, rep[0]) for r in rows]
        else:
            f.unlink()
    tmp = record.with_suffix(".tmp")
    tmp.write_text(fp, encoding="utf-8")
    os.replace(tmp, record)
    return done


def _with_initial_env(row: dict, e: int) -> dict:
    """A resumed row with its initial environment after its seed (rows written before the
    column existed have none)."""
    if "initial_env" in row:
        return row
    out = {}
    for key, v in row.items():
        out[key] = v
        if key == "seed":
            out["initial_env"] = e
    out.setdefault("initial_env", e)
    return out


def write_experiment(out: str | os.PathLike, cfg: ExperimentConfig, executor: str = "local",
                     jobs: int = 1, address: str | None = None) -> tuple[list[dict], list[dict], float]:
    """Run the experiment and write it as an ird-experiment artifact at `out`.

    Files: results.csv (every row), summary.csv and summary.md (final-iteration regret with
    bootstrap intervals), tests.csv (infogain against each baseline, with two or more
    repetitions), stats.json (the tests' protocol and results) and regret.png (the shape of
    Fig. 4.4). Rows of finished repetitions wait in `.OUT.partial/` until the artifact is
    written; run again with the same config after a kill, it resumes: repetitions finished
    there are kept (`resume_partial`), the others run. Returns the summary table, the tests
    and the seconds taken (of this run).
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
        w.save_json(stats_record(cfg, table, tests), "stats.json")
        plot_experiment(rows, w.file("regret.png"))
        wanted = {rep_key(cfg, e, k) for e, k in repetitions(cfg)}
        resumed = sorted(r for r in done if r in wanted)
        w.metrics.update({"seconds": seconds,
                          "runs": len({(r["mode"], r["method"], *repetition(r)) for r in rows}),
                          "resumed_seeds": [list(r) if isinstance(r, tuple) else r for r in resumed]})
    shutil.rmtree(partial, ignore_errors=True)
    return table, tests, seconds


# --- statistics --------------------------------------------------------------------------


BOOTSTRAP_RESAMPLES = 10000
"""Resamples of the percentile bootstrap intervals."""
ALPHA = 0.05
"""The one-sided level each comparison is read at (docs/ird.md, "The statistics")."""




def bootstrap_ci(values: np.ndarray, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0,
                 level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of `values` (resampled with replacement,
    `resamples` times, vectorised); (nan, nan) for no values."""
    x = np.asarray(values, dtype=float)
    if len(x) == 0:
        return float("nan"), float("nan")
    idx = np.random.default_rng(seed).integers(0, len(x), size=(resamples, len(x)))
    means = x[idx].mean(1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def effect_size_dz(diff: np.ndarray) -> float:
    """Standardised paired effect d_z = mean(diff) / sd(diff) (sd with ddof 1; nan below 2
    pairs, +-inf for a constant non-zero difference, up to rounding)."""
    diff = np.asarray(diff, float)
    if len(diff) < 2:
        return float("nan")
    sd = diff.std(ddof=1)
    if sd <= 1e-12 * max(1.0, float(np.abs(diff).max())):  # constant up to rounding
        return float("nan") if diff.mean() == 0 else float(np.copysign(np.inf, diff.mean()))
    return float(diff.mean() / sd)


def paired_t(diff: np.ndarray) -> float:
    """Paired t statistic of the differences (negative: the first method lower)."""
    diff = np.asarray(diff, float)
    if len(diff) < 2:
        return float("nan")
    return float(diff.mean() / max(diff.std(ddof=1) / np.sqrt(len(diff)), 1e-300))


def repetition(row: dict) -> tuple[int, int]:
    """A row's repetition: (initial environment index, seed number); rows written before
    initial environments existed are (0, seed)."""
    return int(row.get("initial_env", 0) or 0), int(row["seed"])


def summarise(rows: list[dict], iteration: int | None = None,
              metric: str = "regret_samples") -> tuple[list[dict], list[dict]]:
    """Final-iteration regret per mode and method (mean and its bootstrap 95% interval over
    repetitions), and paired tests of infogain against the others per mode (pairs: the
    repetitions (initial environment, seed), whose methods share the initial environment,
    deployment set, normaliser and prior particles): against each other method, and against
    the designer's own final proxy in infogain's runs ("infogain < proxy"). Each test: mean
    paired difference with its bootstrap 95% interval, d_z, wins, the exact one-sided
    sign-flip p over the pairs, with two or more initial environments the sign-flip p over
    the initial environments' mean differences (`p_envs`), and the paired t. Modes are never
    pooled: a repetition's two modes share those too, so their pairs are not independent."""
    if not rows:
        return [], []
    last = iteration if iteration is not None else max(r["iteration"] for r in rows)
    fin = [r for r in rows if r["iteration"] == last]
    table, tests = [], []
    modes = sorted({r["mode"] for r in fin})
    methods = [m for m in METHODS if any(r["method"] == m for r in fin)]
    several_envs = len({repetition(r)[0] for r in fin}) > 1

    def stat(vals, f):
        return float(f(vals)) if len(vals) else float("nan")

    for mode in modes:
        by = {m: {repetition(r): r for r in fin if r["mode"] == mode and r["method"] == m} for m in methods}
        for m in methods:
            runs = [by[m][key] for key in sorted(by[m])]
            vals = np.array([r[metric] for r in runs])
            lo, hi = bootstrap_ci(vals)
            first = np.array([r[metric] for r in rows if r["mode"] == mode and r["method"] == m
                              and r["iteration"] == 0])
            ratio = np.array([r["ratio_next"] for r in rows if r["method"] == m and r["mode"] == mode
                              and r["ratio_next"] == r["ratio_next"]])
            table.append({"mode": mode, "method": m, "iteration": last, "n": len(vals),
                          metric: stat(vals, np.mean),
                          f"{metric}_sd": float(vals.std(ddof=1)) if len(vals) > 1 else float("nan"),
                          f"{metric}_ci_low": lo, f"{metric}_ci_high": hi,
                          f"{metric}_first": stat(first, np.mean),
                          "regret_mean": stat(np.array([r["regret_mean"] for r in runs]), np.mean),
                          "regret_proxy": stat(np.array([r["regret_proxy"] for r in runs]), np.mean),
                          "violations_samples": stat(np.array([r["violations_samples"] for r in runs]), np.mean),
                          "w_star_percentile": stat(np.array([r["w_star_percentile"] for r in runs]), np.mean),
                          "ratio_next_median": stat(ratio, np.median)})
        if "infogain" not in by:
            continue
        ig = by["infogain"]
        pairs = [(other, other, key_metric) for other in methods if other != "infogain"
                 for key_metric in (metric, "regret_mean")]
        pairs += [("proxy", "infogain", key_metric) for key_metric in (metric, "regret_mean")]
        for name, other, key_metric in pairs:
            keys = sorted(set(ig) & set(by[other]))
            if len(keys) < 2:
                continue
            a = np.array([ig[key][key_metric] for key in keys])
            b = np.array([by[other][key]["regret_proxy" if name == "proxy" else key_metric] for key in keys])
            d = a - b
            lo, hi = bootstrap_ci(d)
            row = {"mode": mode, "metric": key_metric, "comparison": f"infogain < {name}",
                   "n_pairs": len(keys), "mean_diff": float(d.mean()), "diff_ci_low": lo,
                   "diff_ci_high": hi, "d_z": effect_size_dz(d), "wins": int((a < b).sum()),
                   "p_sign_flip": sign_flip_test(d)}
            if several_envs:
                envs = sorted({k[0] for k in keys})
                env_means = np.array([d[[k[0] == e for k in keys]].mean() for e in envs])
                row.update(n_envs=len(envs), p_envs=sign_flip_test(env_means))
            row["paired_t"] = paired_t(d)
            tests.append(row)
    return table, tests


def stats_record(cfg: ExperimentConfig, table: list[dict], tests: list[dict]) -> dict:
    """stats.json: the protocol of the tests (fixed in docs/ird.md before any run) and their
    results."""
    return {"protocol": {"test": "one-sided paired sign-flip (permutation) test on the mean difference",
                         "alternative": "infogain's final regret lower (mean difference < 0)",
                         "exact_up_to_pairs": EXACT_SIGN_FLIP_MAX, "alpha": ALPHA,
                         "pairs": "repetitions (initial environment, seed) within a mode",
                         "initial_envs": cfg.initial_envs, "seeds": cfg.seeds,
                         "effect_sizes": "mean paired difference (infogain - baseline) and d_z = mean / sd",
                         "intervals": f"percentile bootstrap 95%, {BOOTSTRAP_RESAMPLES} resamples over repetitions",
                         "p_envs": "sign-flip over the initial environments' mean differences (2 or more)",
                         "proxy": "the designer's final proxy in infogain's own run, deployed as it is"},
            "summary": table, "tests": tests}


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

    return ("## Final relative regret of posterior samples (mean over repetitions, bootstrap 95%"
            " interval)\n\n" + md(table)
            + "\n## Information gain against the baselines (paired over repetitions (initial"
            " environment, seed), per mode, one-sided)\n\n" + md(tests))
