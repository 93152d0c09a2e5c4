"""The natural-adversarial frontier of a robot (thesis §6.4, Algorithm 5).

For each of `seeds` histories, `rounds` rounds of `per_round` adversary runs (eq. 6.10,
`hrirobust.rigid.adversary`): the first round's lambdas evenly spaced in log space over
[lam_min, lam_max], each later round's strictly between two adjacent lambdas of that seed's history
where LARGEST-JUMP (Alg. 6) finds naturalness rising most (`hrirobust.rigid.frontier_math.next_lambdas`,
never a lambda the history has). The runs of one
round, over all seeds, are independent and go to an executor (`hrirobust.core.executors`: local
processes or Ray; on a cluster OUT's folder must be on a filesystem every node sees, and a run
whose artifact the driver cannot see is a one-line error, docs/scale.md). Every point is (naturalness, adversarialness) of one adversary; the frontier
is their Pareto set and the robustness score the area under it (lower is more robust).

Resumable: each finished run is written at once as its own artifact under `OUT.runs/`, named by its
lambda, seed and a hash of everything it depends on (robot, human, canonical data, adversary
config, lambda, seed; `run_name`), never by the round that asked for it: a rerun after a kill, a
later round or a later frontier at OUT asking for the same (lambda, seed) finds it and does not
train it again, and the frontier lists it once. Later rounds' lambdas follow from the
earlier runs' naturalness, so a resumed frontier asks for the same runs. The frontier artifact
(kind "rigid-frontier") holds every run (`runs/<name>/`, an adversary policy artifact with its
measure), `points.csv`, the Pareto set and AUC in its metrics, `frontier.png` (thesis Figs.
6.7/6.10: points numbered, the frontier in orange) and, for the Pareto points, `videos/P<i>.mp4`
(the adversary with the robot); the PNG names each numbered point's video.

One concern, over ~450 lines: the frontier (its rounds of runs, their resumable artifacts, its
own artifact and picture); its arithmetic (Pareto set, AUC, LARGEST-JUMP) is `frontier_math`.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import re
import shutil
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hrirobust.core.artifacts import is_artifact, load_artifact, manifest_sha256, write_artifact
from hrirobust.core.errors import UsageError
from hrirobust.rigid.adversary import AdversaryConfig
from hrirobust.rigid.measures import MeasureConfig

KIND = "rigid-frontier"
SCHEMA = 1


@dataclasses.dataclass(frozen=True)
class FrontierConfig:
    adversary: AdversaryConfig = dataclasses.field(default_factory=AdversaryConfig)
    """Each run's settings (`--set adversary.ppo.total_steps=...`); its `lam` and `seed` are set per run."""
    rounds: int = 3
    """d of Alg. 5: refinement rounds."""
    per_round: int = 6
    """k of Alg. 5: lambdas per round and seed."""
    seeds: int = 3
    """Independent histories (thesis: 3 x 6 x 3 = 54 runs)."""
    lam_min: float = 1e-5
    lam_max: float = 10.0
    window: int = 2
    """LARGEST-JUMP's sliding window L."""
    executor: Literal["local", "ray"] = "local"
    jobs: int = 1
    """Runs at once."""
    address: str | None = None
    """Ray cluster address (executor ray)."""
    batch_members: int | None = None
    """Adversaries of a round trained together in one process by population-batched PPO
    (`hrirobust.rl.population`; each run is the one it gets alone). Default: a round's runs split
    evenly over the `jobs` workers; 1: one run per job (the per-process path)."""
    videos: bool = True
    """Render the Pareto points' adversaries with the robot (MP4) and label the PNG with them."""
    seed: int = 0
    """Base seed; history i uses seed + i."""

    def __post_init__(self):
        for k in ("rounds", "per_round", "seeds", "jobs", "window"):
            if getattr(self, k) < 1:
                raise UsageError(f"--{k.replace('_', '-')} {getattr(self, k)} must be at least 1")
        if self.batch_members is not None and self.batch_members < 1:
            raise UsageError(f"--batch-members {self.batch_members} must be at least 1")
        if not (np.isfinite(self.lam_min) and np.isfinite(self.lam_max)) or not 0 < self.lam_min < self.lam_max:
            raise UsageError(f"lambda range [{self.lam_min}, {self.lam_max}]: give 0 < lam_min < lam_max "
                             "(Alg. 5 spaces lambdas in log space, so lambda must be positive)")
        if self.rounds > 1 and self.per_round < 2:
            raise UsageError("--per-round must be at least 2 when --rounds > 1 (LARGEST-JUMP needs two runs)")


# ------------------------------------------------------------------ identities


def spec_id(spec: str | None) -> str:
    """A stable id of a policy spec: the manifest hash of its artifact (and member name)."""
    if spec is None or spec == "static":
        return "static"
    from hrirobust.humans.partners import parse_partner

    path, member = parse_partner(spec)
    if not is_artifact(path):
        raise UsageError(f"{spec}: not an artifact directory (give a policy artifact or POPULATION#member)")
    return manifest_sha256(path)[:16] + (f"#{member}" if member else "")


def _run_key(ids: dict, adv_cfg: dict, lam: float, seed: int) -> str:
    blob = json.dumps({"ids": ids, "cfg": adv_cfg, "lam": float(f"{lam:.12g}"), "seed": int(seed)}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def run_name(lam: float, seed: int, key: str) -> str:
    """A run's name under `OUT.runs/` and `OUT/runs/`: its lambda, seed and key (`_run_key`), and
    nothing of the round or position that asked for it, so a (lambda, seed) asked for again, in
    this frontier or by a later one at OUT, names the run already written. A plain file name
    (points.csv's readers check it): 1e+05 is written 1e05."""
    return f"lam{lam:.3g}-s{seed}-{key}".replace("+", "")


def check_out(out: Path, robot_id: str) -> None:
    """A frontier (or its unfinished runs) already at `out` for another robot is a usage error."""
    if is_artifact(out):
        art = load_artifact(out, what="--out")
        if art.kind != KIND:
            raise UsageError(f"--out {out} is a '{art.kind}' artifact, not a frontier; choose another path")
        if art.meta.get("robot_id") != robot_id:
            raise UsageError(f"--out {out} is the frontier of another robot ({art.config.get('robot')}); "
                             "choose another --out for this robot")
    runs = runs_dir(out)
    if runs.is_dir():
        for p in runs.iterdir():
            if is_artifact(p):
                rid = load_artifact(p).meta.get("rigid", {}).get("robot_id")
                if rid is not None and rid != robot_id:
                    raise UsageError(f"--out {out}: its unfinished runs ({runs}) are of another robot; "
                                     "choose another --out or remove them")
                break


def runs_dir(out: Path) -> Path:
    return out.parent / f"{out.name}.runs"


# ------------------------------------------------------------------ one run


def run_one(job: dict) -> dict:
    """Train and write one adversary run, or read it back if it is already written (module level:
    executor workers pickle it)."""
    return run_group({"runs": [job]})[0]


def run_group(job: dict) -> list[dict]:
    """`run_one` of every run of `job["runs"]`: those not written yet are trained together
    (`rigid.adversary.train_adversaries`, population-batched PPO) and each written as it would be
    alone. Module level, for the executors. `job["loaders"]` ({artifact kind: loader}, the
    driver's `humans.partners.partner_loaders()`) are registered first: a spawned worker has not
    imported the layer that registered them (a PALM robot's, `hrirobust.palm`)."""
    rows: list[dict | None] = [_reused(j) for j in job["runs"]]
    todo_at = [i for i, r in enumerate(rows) if r is None]
    todo = [job["runs"][i] for i in todo_at]
    if todo:
        import torch

        torch.set_num_threads(1)
        from hrirobust.core.config import config_from_dict
        from hrirobust.core.trajectories import load_pair_trajectories
        from hrirobust.humans.partners import load_partner, register_partner_loader

        for kind, loader in (job.get("loaders") or {}).items():
            register_partner_loader(kind, loader)
        from hrirobust.rigid.adversary import train_adversaries, write_adversary
        from hrirobust.rl.policies import load_policy

        loaded: dict[tuple, Any] = {}

        def once(what: str, spec: str, load):
            if (what, spec) not in loaded:  # the runs of a group share their inputs
                loaded[what, spec] = load(spec)
            return loaded[what, spec]

        args = []
        for j in todo:
            cfg = config_from_dict(AdversaryConfig, {**j["adversary"], "lam": j["lam"], "seed": j["seed"]})
            canonical = once("canonical", j["canonical"], lambda s: load_pair_trajectories(s, "--canonical"))
            robot = once("robot", j["robot"], lambda s: load_partner(s, "robot", single_agent_ok=True))
            human = once("human", j["human"], lambda s: load_partner(s, "human"))
            init = once("init", j["init"], lambda s: load_policy(s, agent="human", what="--init")) if j.get("init") else None
            args.append((robot, human, canonical, cfg, init))
        results = train_adversaries(args, batch_members=len(args))
        for i, j, res, (_, _, canonical, cfg, _) in zip(todo_at, todo, results, args):
            out = Path(j["out"])
            row = {"name": out.name, "seed": j["seed"], "round": j["round"], "index": j["index"],
                   **{k: v for k, v in res["metrics"].items() if k != "return_range"}}
            write_adversary(out, res, canonical, cfg, meta={"key": j["key"], "robot_id": j["ids"]["robot"], "row": row})
            rows[i] = {**row, "reused": False}
    return rows


def _reused(job: dict) -> dict | None:
    """The row of a run already written at its `out` with its key (None: not written), with the
    round and index of the job now asking for it (a run of an earlier frontier at OUT may have
    been asked for by another round there)."""
    out = Path(job["out"])
    if is_artifact(out):
        rig = load_artifact(out).meta.get("rigid", {})
        if rig.get("key") == job["key"]:
            return {**rig["row"], "round": job["round"], "index": job["index"], "reused": True}
    return None


def group_size(cfg: FrontierConfig, n_runs: int) -> int:
    """Runs per batched group of a round: `cfg.batch_members`, else the round's runs split evenly
    over the `cfg.jobs` workers; 1 where population batching does not apply to the adversaries' PPO."""
    from hrirobust.rl.population import why_not_batched_config

    if cfg.batch_members is not None:
        return cfg.batch_members
    if n_runs <= 1 or why_not_batched_config(cfg.adversary.ppo) is not None:
        return 1
    return -(-n_runs // cfg.jobs)


# ------------------------------------------------------------------ the frontier


def run_frontier(robot: str, human: str, canonical: str, cfg: FrontierConfig, out: str | Path,
                 init: str | None = None, log=None) -> dict[str, Any]:
    """Algorithm 5 over `cfg.seeds` histories; writes the frontier artifact at `out`.

    Args:
        robot: robot policy spec (policy artifact, or POPULATION#member for its robot; an artifact
            of a kind registered with `humans.partners.register_partner_loader`, e.g. a palm-model
            once `hrirobust.palm` is imported, whose loader the workers get with their runs).
        human: synthetic human spec (the adversaries' warm start).
        canonical: canonical pair-trajectories artifact.
        cfg: see `FrontierConfig`.
        out: the frontier artifact directory (runs go to `OUT.runs/` until it is written).
        init: a base adversary policy artifact to warm-start every run from instead of `human`.
        log: optional callable(str) for progress lines.
    """
    from hrirobust.core.executors import located, make_executor, not_here
    from hrirobust.core.trajectories import load_pair_trajectories
    from hrirobust.humans.partners import partner_loaders
    from hrirobust.rigid.frontier_math import frontier_auc, next_lambdas, pareto_mask

    out = Path(out)
    canon = load_pair_trajectories(canonical, "--canonical")
    ids = {"robot": spec_id(robot), "human": spec_id(human), "canonical": manifest_sha256(canonical)[:16],
           "init": spec_id(init) if init else None}
    check_out(out, ids["robot"])
    synthetic = _check_policies(robot, human, canon)
    adversary = cfg.adversary
    if adversary.return_range is None:  # one range for every run, resolved once (runs are keyed by it)
        from hrirobust.rigid.adversary import resolve_range

        natural, worst = resolve_range(adversary, canon, synthetic)
        adversary = dataclasses.replace(adversary, return_range=(float(f"{natural:.6g}"), float(f"{worst:.6g}")),
                                        range_from=None)
    adv_cfg = dataclasses.asdict(adversary)
    adv_cfg.pop("lam"), adv_cfg.pop("seed")
    if cfg.adversary.measure == MeasureConfig():  # keys of runs made before the section existed
        adv_cfg.pop("measure")
    runs = runs_dir(out)
    loaders = partner_loaders()  # robots of kinds a higher layer loads (a PALM robot), for the workers
    history: dict[int, list[dict]] = {s: [] for s in range(cfg.seeds)}
    rows: list[dict] = []  # each distinct run once, in the order first asked for
    listed: set[str] = set()
    repeated = 0
    with make_executor(cfg.executor, cfg.jobs, cfg.address) as ex:
        for rnd in range(cfg.rounds):
            jobs = []
            for s in range(cfg.seeds):
                h = history[s]
                lams = next_lambdas([r["naturalness"] for r in h], [r["lambda"] for r in h], cfg.per_round,
                                    cfg.lam_min, cfg.lam_max, cfg.window)
                for j, lam in enumerate(lams):
                    seed = cfg.seed + s
                    key = _run_key(ids, adv_cfg, float(lam), seed)
                    name = run_name(float(lam), seed, key)  # the run's identity only: a repeat reuses it
                    prior = out / "runs" / name
                    jobs.append({"out": str(runs / name), "prior": str(prior), "key": key, "ids": ids,
                                 "robot": robot, "human": human, "canonical": str(canonical), "init": init,
                                 "adversary": adv_cfg, "lam": float(lam), "seed": seed, "round": rnd, "index": j,
                                 "history": s})
            for job in jobs:  # runs of an earlier frontier written at OUT count as finished too
                if not is_artifact(job["out"]) and is_artifact(job["prior"]):
                    runs.mkdir(parents=True, exist_ok=True)
                    shutil.copytree(job["prior"], job["out"])
            first: dict[str, dict] = {}  # a run asked for twice in a round is sent once
            for job in jobs:
                first.setdefault(job["key"], job)
            uniq = list(first.values())
            size = group_size(cfg, len(uniq))
            sent = [{k: v for k, v in job.items() if k not in ("prior", "history")} for job in uniq]
            groups = [ex.submit(located, run_group, {"runs": sent[g:g + size], "loaders": loaders}) for g in range(0, len(uniq), size)]
            got = {}
            for g, fut in zip(range(0, len(uniq), size), groups):
                rows_g, node = fut.result()
                for job, row in zip(uniq[g:g + size], rows_g):
                    got[job["key"]] = (row, node)
            for job in jobs:
                row, node = got[job["key"]]
                if node is not None and not is_artifact(job["out"]):  # written on another machine
                    raise UsageError(not_here(f"adversary run {Path(job['out']).name}", node, job["out"]))
                row = {**row, "history": job["history"]}
                history[job["history"]].append(row)  # a seed's history sees every run it asked for
                again = row["name"] in listed
                if again:
                    repeated += 1
                else:
                    listed.add(row["name"])
                    rows.append(row)
                if log is not None:
                    log(f"round {rnd + 1}/{cfg.rounds} seed {job['history']} lambda {job['lam']:.3g}: "
                        f"naturalness {row['naturalness']:.3f} adversarialness {row['adversarialness']:.3f}"
                        + (" (a repeat of an earlier run)" if again else " (reused)" if row.get("reused") else ""))
    x = np.array([r["naturalness"] for r in rows])
    y = np.array([r["adversarialness"] for r in rows])
    mask = pareto_mask(x, y)
    for i, r in enumerate(rows):
        r["point"], r["pareto"] = i, bool(mask[i])
    auc = frontier_auc(x, y)
    auc_linear = frontier_auc(x, y, kind="linear")
    videos = _render_videos(rows, runs, robot, canon, out) if cfg.videos else {}
    metrics = {"auc": round(auc, 4), "auc_linear": round(auc_linear, 4), "runs": len(rows),
               "pareto_points": int(mask.sum()), "reused": sum(bool(r.get("reused")) for r in rows),
               "repeated": repeated,
               "run_cpu_s_mean": round(float(np.mean([float(r["cpu_s"]) for r in rows] or [0])), 2)}
    config = {"robot": robot, "human": human, "canonical": str(canonical), "init": init, **dataclasses.asdict(cfg)}
    with write_artifact(out, KIND, SCHEMA, config=config, inputs=[canonical]) as w:
        for r in rows:
            shutil.copytree(runs / r["name"], w.file(f"runs/{r['name']}/x").parent, dirs_exist_ok=True)
        for name, tmp in videos.items():
            shutil.copy(tmp, w.file(f"videos/{name}"))
        w.save_csv([{k: v for k, v in r.items() if k != "reused"} for r in rows], "points.csv")
        plot_frontiers({"frontier": (x, y)}, w.file("frontier.png"),
                       labels={r["point"]: r.get("video") for r in rows if r["pareto"]},
                       title=f"natural-adversarial frontier (AUC {auc:.3f})")
        w.meta.update(robot_id=ids["robot"], ids=ids, env_id=canon.env_id, env_kwargs=dict(canon.env_kwargs),
                      return_range=list(adversary.return_range) if adversary.return_range is not None else None)
        w.metrics.update(metrics)
    shutil.rmtree(runs, ignore_errors=True)
    shutil.rmtree(out.parent / f"{out.name}.videos", ignore_errors=True)
    return {"out": str(out), **metrics}


def _check_policies(robot: str, human: str, canon):
    """Usage errors for policies that do not fit the canonical data; returns the loaded human."""
    from hrirobust.humans.partners import load_partner
    from hrirobust.rigid.adversary import check_canonical

    synthetic = load_partner(human, "human")
    check_canonical(canon, load_partner(robot, "robot", single_agent_ok=True), synthetic)
    return synthetic


def _render_videos(rows: list[dict], runs: Path, robot: str, canon, out: Path) -> dict[str, Path]:
    """MP4 of each Pareto point's adversary with the robot; a failed render is noted, not fatal."""
    from hrirobust.envs.assistive.render import render_episode
    from hrirobust.humans.partners import load_partner
    from hrirobust.rl.policies import load_policy

    tmp = out.parent / f"{out.name}.videos"
    tmp.mkdir(parents=True, exist_ok=True)
    r_pol = load_partner(robot, "robot", single_agent_ok=True)
    made = {}
    for r in rows:
        if not r["pareto"]:
            continue
        name = f"P{r['point']}.mp4"
        try:
            adv = load_policy(runs / r["name"], agent="human")
            render_episode(canon.env_id, r_pol, adv, tmp / name, seed=r["point"], env_kwargs=dict(canon.env_kwargs),
                           width=320, height=240)
            made[name] = tmp / name
            r["video"] = f"videos/{name}"
        except Exception as e:  # no GL context, no ffmpeg: the frontier stands without its videos
            r["video"] = f"(not rendered: {type(e).__name__})"
    return made


def plot_frontiers(curves: dict[str, tuple[np.ndarray, np.ndarray]], path: str | Path,
                   labels: dict[int, str | None] | None = None, title: str = "") -> None:
    """Points and Pareto frontier of one or more robots in the natural-adversarial plane (thesis
    Figs. 6.7 and 6.10); with one curve, `labels` {point: video} numbers the Pareto points and lists
    their videos beside the plot."""
    from hrirobust.core.plots import save_figure, subplots
    from hrirobust.rigid.frontier_math import pareto_front

    fig, ax = subplots(figsize=(7.5 if labels else 5.5, 4.5))
    colors = ["tab:orange", "tab:blue", "tab:green", "tab:red", "tab:purple"]
    for i, (name, (x, y)) in enumerate(curves.items()):
        c = colors[i % len(colors)]
        ax.scatter(x, y, s=18, color="tab:gray" if len(curves) == 1 else c, alpha=0.6,
                   label="adversaries" if len(curves) == 1 else None)
        if len(x):
            fx, fy = pareto_front(np.clip(x, 0, 1), np.clip(y, 0, 1))
            sx = np.concatenate([[0.0], np.repeat(fx, 2)])
            sy = np.concatenate([np.repeat(fy, 2), [0.0]])
            ax.plot(sx, sy, color=c, lw=2, label=name if len(curves) > 1 else "frontier")
    if labels:
        (x, y), = curves.values()
        lines = []
        for p, video in sorted(labels.items()):
            ax.annotate(f"P{p}", (x[p], y[p]), xytext=(4, 4), textcoords="offset points", fontsize=8)
            lines.append(f"P{p}: {video or '-'}")
        fig.text(0.70, 0.5, "\n".join(lines[:30]), fontsize=7, va="center", family="monospace")
        fig.subplots_adjust(right=0.68)
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.05)
    ax.set_xlabel("naturalness")
    ax.set_ylabel("adversarialness")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="upper right")
    save_figure(fig, path, tight=False, dpi=120)


def load_frontier(path: str | Path, robot: str | None = None, what: str = "--frontier") -> dict:
    """A frontier artifact's points and meta; with `robot`, a frontier of another robot is a usage error."""
    art = load_artifact(path, KIND, SCHEMA, what=what)
    if robot is not None and art.meta.get("robot_id") != spec_id(robot):
        raise UsageError(f"{what} {path} is the frontier of another robot ({art.config.get('robot')}), "
                         f"not of {robot}; compute a frontier of this robot first (rigid-frontier)")
    rows = _read_points(art, f"{what} {path}")
    return {"path": Path(path), "rows": rows, "meta": art.meta, "metrics": art.metrics, "config": art.config}


POINT_NUMBERS = ("naturalness", "adversarialness", "robot_return", "lambda", "success")
"""The columns of points.csv read as numbers (finite, every row)."""
_RUN_NAME = re.compile(r"[A-Za-z0-9_\-][A-Za-z0-9_.\-]*")


def _read_points(art, where: str) -> list[dict]:
    """The rows of a frontier's `points.csv`, checked: the columns the readers use are there, the
    numbers are finite numbers, `pareto` is a boolean, `name` names a run (a plain file name), and
    there are as many rows as the manifest records runs. A damaged file is a UsageError naming the
    file, the row and the column, never a table of zeros."""
    file = f"{where}/points.csv"
    try:
        rows = art.load_csv("points.csv")
    except (UnicodeDecodeError, csv.Error) as e:
        raise UsageError(f"{file}: not a CSV table ({e}); re-create the frontier") from None
    columns = ("name", *POINT_NUMBERS, "pareto")
    header = set(rows[0]) if rows else set()
    missing = [c for c in columns if c not in header]
    if not rows or missing:
        what = "no rows" if not rows else f"no column {', '.join(missing)}"
        raise UsageError(f"{file}: {what} (a frontier's points need columns {', '.join(columns)}); "
                         "re-create the frontier")
    for i, r in enumerate(rows, 1):  # data rows, after the header
        if None in r:
            raise UsageError(f"{file} row {i}: more cells than columns; re-create the frontier")
        for k in POINT_NUMBERS:
            v = r[k]
            try:
                x = float(v)
            except (TypeError, ValueError):
                x = math.nan
            if not math.isfinite(x):
                raise UsageError(f"{file} row {i}, column {k}: {str(v)[:40]!r} is not a finite number; "
                                 "re-create the frontier")
            r[k] = x
        if r["pareto"] not in ("True", "False", "true", "false", "1", "0"):
            raise UsageError(f"{file} row {i}, column pareto: {str(r['pareto'])[:40]!r} is not True or False; "
                             "re-create the frontier")
        r["pareto"] = r["pareto"] in ("True", "true", "1")
        if not isinstance(r["name"], str) or not _RUN_NAME.fullmatch(r["name"]):
            raise UsageError(f"{file} row {i}, column name: {str(r['name'])[:40]!r} is not a run name; "
                             "re-create the frontier")
    runs = art.metrics.get("runs")
    if isinstance(runs, int) and not isinstance(runs, bool) and runs != len(rows):
        raise UsageError(f"{file}: {len(rows)} rows, but the manifest records {runs} runs; re-create the frontier")
    return rows
