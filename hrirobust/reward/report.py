"""A Table 3.1-shaped markdown report from reward-eval artifacts (`reward-table`).

Rows are learned rewards. Each row gathers: the reward artifact's train/val/test accuracy, its
feature view and its teacher (from the preference set it was fitted on); from a `returns`
evaluation, the learned return, true return and success of PREF (the first data source) and GT
(the second); from an `epic` evaluation against the true reward, the distance on the first
coverage set (reward learning, RewL) and the second (RL); from a `kl` evaluation, the symmetric KL.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from hrirobust.core.artifacts import atomic_file, is_artifact, load_artifact
from hrirobust.core.errors import UsageError
from hrirobust.prefs.dataset import KIND as PREFS_KIND
from hrirobust.reward.eval import KIND as EVAL_KIND
from hrirobust.reward.eval import SCHEMA as EVAL_SCHEMA
from hrirobust.reward.model import KIND as REWARD_KIND
from hrirobust.reward.model import SCHEMA as REWARD_SCHEMA

THESIS_REACHER = ("thesis Table 3.1, Reacher", "full", "oracle", 0.954, 0.956, 0.966,
                  (44.988, 3.395), (-42.716, -5.560), (0.100, 0.827))
THESIS_ROWS = {  # thesis Table 3.1 by env family (3 seeds, 52,326 pairs, full view, oracle)
    "Reacher": THESIS_REACHER,
    "Feeding": ("thesis Table 3.1, Feeding", "full", "oracle", 0.987, 0.976, 0.976,
                (277.152, 124.016), (-27.432, 128.933), (0.603, 0.990)),
    "Itch": ("thesis Table 3.1, Itching", "full", "oracle", 0.954, 0.933, 0.928,
             (16.588, 10.282), (-47.190, 248.397), (0.013, 0.970)),
}
_SEED = re.compile(r"-s\d+$")


def find_evals(paths: list[str | os.PathLike]) -> list:
    """reward-eval artifacts at the given paths or directly inside them (other kinds inside a
    folder are skipped; a path that is an artifact of another kind, or of a newer schema, is an
    error)."""
    arts = []
    for p in map(Path, paths):
        if is_artifact(p):
            arts.append(load_artifact(p, EVAL_KIND, EVAL_SCHEMA, what="--eval"))
            continue
        cands = sorted(c for c in p.iterdir() if is_artifact(c)) if p.is_dir() else []
        if not cands:
            raise UsageError(f"--eval {p}: neither a reward-eval artifact nor a folder of them")
        for c in cands:
            if load_artifact(c, what="--eval").kind == EVAL_KIND:
                arts.append(load_artifact(c, EVAL_KIND, EVAL_SCHEMA, what="--eval"))
    if not arts:
        raise UsageError(f"--eval {', '.join(map(str, paths))}: no reward-eval artifacts found")
    return arts


def _teacher(reward_art) -> str:
    for inp in reward_art.manifest.get("inputs", {}):
        if is_artifact(inp):
            a = load_artifact(inp)
            if a.kind == PREFS_KIND:
                t = a.meta.get("teacher", {})
                if t.get("name"):  # what the teacher was, composed kinds included
                    return t["name"]
                kind = t.get("kind", "?")
                extra = {"stochastic": "beta", "myopic": "gamma", "mistakes": "mistake_eps",
                         "skip": "skip_threshold", "equal": "equal_threshold"}.get(kind)
                return f"{kind} ({extra} {t.get(extra)})" if extra else kind
    return "?"


def _f(x, nd=3) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def _pair(a, b, nd=3) -> str:
    return f"{_f(a, nd)} / {_f(b, nd)}"


def _reward_behind(path, depth: int = 3) -> str | None:
    """The reward artifact a data source was made with, found through the artifacts' recorded
    inputs (trajectories <- policy <- reward), or None."""
    if depth < 0 or not is_artifact(path):
        return None
    a = load_artifact(path)
    if a.kind == REWARD_KIND:
        return str(path)
    for inp in a.manifest.get("inputs", []):
        found = _reward_behind(inp, depth - 1)
        if found is not None:
            return found
    return None


def _row_key(a) -> str | None:
    """The reward an evaluation's row belongs to: its --reward; for a KL evaluation run without
    one, the reward behind its data sources (the policy's), else the evaluation itself (a row of
    its own, not dropped); None for evaluations of the true reward alone."""
    rewards = [r for r in a.meta.get("rewards", []) if r != "true"]
    if rewards:
        return rewards[0]
    if a.meta.get("mode") == "kl":
        for d in reversed(a.meta.get("data", [])):
            found = _reward_behind(d)
            if found is not None:
                return found
        return str(a.path)
    return None


def collect_rows(arts: list) -> list[dict]:
    rows: dict[str, dict] = {}
    for a in arts:
        key = _row_key(a)
        if key is None:
            continue
        row = rows.setdefault(key, {"reward": key})
        mode, m = a.meta.get("mode"), a.metrics
        data = [Path(d).name for d in a.meta.get("data", [])]
        if mode == "returns" and len(data) >= 2:
            for who, name in (("pref", data[0]), ("gt", data[1])):
                for k in ("learned_return", "true_return", "success"):
                    row[f"{who}_{k}"] = m.get(f"{name}/{k}")
            row["prefers_pref"] = m.get(f"prefers {data[0]} over {data[1]}")
            row["episodes"] = m.get(f"{data[0]}/episodes")
        elif mode == "epic":
            cov = [Path(c).name for c in a.meta.get("coverage", [])]
            vals = {k.split("@", 1)[1]: v for k, v in m.items() if k.startswith("epic/") and "true" in k}
            row["epic_rewl"] = vals.get(cov[0]) if cov else None
            row["epic_rl"] = vals.get(cov[1]) if len(cov) > 1 else None
        elif mode == "kl":
            row["kl"] = m.get("kl/kl")
    for key, row in rows.items():
        if is_artifact(key) and load_artifact(key).kind == REWARD_KIND:  # not a KL run's own row
            r = load_artifact(key, REWARD_KIND, REWARD_SCHEMA, what="reward")
            row.update({f"{s}_acc": r.metrics.get(f"{s}/accuracy") for s in ("train", "val", "test")})
            row["features"] = r.config.get("features", "?")
            row["teacher"] = _teacher(r)
            row["mode"] = _mode(r)
            row["env"] = r.meta.get("env_id", "")
    return list(rows.values())


def _mode(reward_art) -> str:
    """How the reward was fitted: thesis (one step per pair) or fast (batched), and its inputs."""
    schedule = reward_art.meta.get("schedule", reward_art.config.get("schedule", "batched"))
    inputs = reward_art.meta.get("inputs", "standardised")
    name = {"thesis": "thesis", "batched": "fast", "accumulate": "accumulate"}.get(schedule, schedule)
    return f"{name} ({inputs})"


STATS = ("train_acc", "val_acc", "test_acc", "pref_learned_return", "gt_learned_return", "pref_true_return",
         "gt_true_return", "pref_success", "gt_success", "epic_rewl", "epic_rl", "kl")


def group_seeds(rows: list[dict], per_seed: bool = False) -> list[dict]:
    """Rows whose reward names differ only by a trailing -s<seed> merged: each statistic becomes
    (mean, std, n) over the seeds that have it; prefers_pref becomes (yes count, n). With
    `per_seed`, every reward keeps a row of its own (n = 1), in the same shape."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        name = Path(r["reward"]).name
        key = (name if per_seed else _SEED.sub("", name), r.get("mode", "?"), r.get("features", "?"),
               r.get("teacher", "?"))
        groups.setdefault(key, []).append(r)
    out = []
    for (name, mode, feats, teacher), rs in groups.items():
        g: dict = {"reward": name, "mode": mode, "features": feats, "teacher": teacher, "seeds": len(rs),
                   "env": rs[0].get("env", "")}
        for k in STATS:
            vals = [r[k] for r in rs if r.get(k) is not None]
            g[k] = (float(np.mean(vals)), float(np.std(vals)), len(vals)) if vals else None
        prefs = [bool(r["prefers_pref"]) for r in rs if r.get("prefers_pref") is not None]
        g["prefers_pref"] = (sum(prefs), len(prefs)) if prefs else None
        out.append(g)
    return out


def _ms(stat, nd=3) -> str:
    if stat is None:
        return "-"
    mean, std, n = stat
    return f"{mean:.{nd}f}" if n < 2 else f"{mean:.{nd}f} ± {std:.{nd}f}"


def _prefers(pref) -> str:
    if pref is None:
        return "-"
    yes, n = pref
    return ("yes" if yes else "no") if n == 1 else f"{yes} of {n} seeds"


def _thesis_row(env: str):
    for family, row in THESIS_ROWS.items():
        if family in env:
            return row
    return None


def table_markdown(paths: list[str | os.PathLike], per_seed: bool = False) -> str:
    """Table 3.1 in the thesis' shape: one row per (reward, mode), mean ± std over its seeds
    (rewards named NAME-s0, NAME-s1, ... are seeds of NAME), the thesis' row of the env beside;
    `per_seed`: one row per reward artifact instead."""
    rows = group_seeds(collect_rows(find_evals(paths)), per_seed)
    lines = [
        "| reward | mode | features | teacher | seeds | Train | Val | Test | Learned (pref / gt) | True (pref / gt) | Success (pref / gt) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['reward']} | {r['mode']} | {r['features']} | {r['teacher']} | {r['seeds']} | "
            f"{_ms(r['train_acc'])} | {_ms(r['val_acc'])} | {_ms(r['test_acc'])} | "
            f"{_ms(r['pref_learned_return'])} / {_ms(r['gt_learned_return'])} | "
            f"{_ms(r['pref_true_return'])} / {_ms(r['gt_true_return'])} | "
            f"{_ms(r['pref_success'])} / {_ms(r['gt_success'])} |")
    for env in dict.fromkeys(r["env"] for r in rows):
        th = _thesis_row(env)
        if th is None:
            continue
        name, feats, teacher, tr, va, te, lr, trr, su = th
        lines.append(f"| *{name}* | thesis (raw) | {feats} | {teacher} | 3 | {tr:.3f} | {va:.3f} | {te:.3f} | "
                     f"{_pair(*lr)} | {_pair(*trr)} | {_pair(*su)} |")
    lines += ["", "| reward | mode | EPIC to true, RewL / RL | symmetric KL (RewL, RL) | learned reward prefers PREF over GT |",
              "|---|---|---|---|---|"]
    for r in rows:
        pref = r["prefers_pref"]
        lines.append(f"| {r['reward']} | {r['mode']} | {_ms(r['epic_rewl'])} / {_ms(r['epic_rl'])} | "
                     f"{_ms(r['kl'])} | {_prefers(pref)} |")
    return "\n".join(lines) + "\n"


def write_table(paths: list[str | os.PathLike], out: str | os.PathLike | None = None,
                per_seed: bool = False) -> str:
    """The report of the reward-eval artifacts at `paths`; with `out`, also written to that file."""
    text = table_markdown(paths, per_seed)
    if out is not None:
        with atomic_file(out) as f:
            f.write(text)
    return text
