"""A Table 3.1-shaped markdown report from reward-eval artifacts (`reward-table`).

Rows are learned rewards. Each row gathers: the reward artifact's train/val/test accuracy, its
feature view and its teacher (from the preference set it was fitted on); from a `returns`
evaluation, the learned return, true return and success of PREF (the first data source) and GT
(the second); from an `epic` evaluation against the true reward, the distance on the first
coverage set (reward learning, RewL) and the second (RL); from a `kl` evaluation, the symmetric KL.
"""

from __future__ import annotations

import os
from pathlib import Path

from hrirobust.core.artifacts import atomic_file, is_artifact, load_artifact
from hrirobust.core.errors import UsageError
from hrirobust.prefs.dataset import KIND as PREFS_KIND
from hrirobust.reward.eval import KIND as EVAL_KIND
from hrirobust.reward.eval import SCHEMA as EVAL_SCHEMA
from hrirobust.reward.model import KIND as REWARD_KIND
from hrirobust.reward.model import SCHEMA as REWARD_SCHEMA

THESIS_REACHER = ("thesis Table 3.1, Reacher", "full", "oracle", 0.954, 0.956, 0.966,
                  (44.988, 3.395), (-42.716, -5.560), (0.100, 0.827))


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
                kind = t.get("kind", "?")
                extra = {"stochastic": "beta", "myopic": "gamma", "mistakes": "mistake_eps",
                         "skip": "skip_threshold", "equal": "equal_threshold"}.get(kind)
                return f"{kind} ({extra} {t.get(extra)})" if extra else kind
    return "?"


def _f(x, nd=3) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def _pair(a, b, nd=3) -> str:
    return f"{_f(a, nd)} / {_f(b, nd)}"


def collect_rows(arts: list) -> list[dict]:
    rows: dict[str, dict] = {}
    for a in arts:
        rewards = [r for r in a.meta.get("rewards", []) if r != "true"]
        if not rewards:
            continue
        key = rewards[0]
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
        if is_artifact(key):
            r = load_artifact(key, REWARD_KIND, REWARD_SCHEMA, what="reward")
            row.update({f"{s}_acc": r.metrics.get(f"{s}/accuracy") for s in ("train", "val", "test")})
            row["features"] = r.config.get("features", "?")
            row["teacher"] = _teacher(r)
    return list(rows.values())


def table_markdown(paths: list[str | os.PathLike]) -> str:
    rows = collect_rows(find_evals(paths))
    lines = [
        "| reward | features | teacher | Train | Val | Test | Learned (pref/gt) | True (pref/gt) | Success (pref/gt) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {Path(r['reward']).name} | {r.get('features', '?')} | {r.get('teacher', '?')} | "
            f"{_f(r.get('train_acc'))} | {_f(r.get('val_acc'))} | {_f(r.get('test_acc'))} | "
            f"{_pair(r.get('pref_learned_return'), r.get('gt_learned_return'))} | "
            f"{_pair(r.get('pref_true_return'), r.get('gt_true_return'))} | "
            f"{_pair(r.get('pref_success'), r.get('gt_success'))} |")
    name, feats, teacher, tr, va, te, lr, trr, su = THESIS_REACHER
    lines.append(f"| *{name}* | {feats} | {teacher} | {tr:.3f} | {va:.3f} | {te:.3f} | "
                 f"{_pair(*lr)} | {_pair(*trr)} | {_pair(*su)} |")
    lines += ["", "| reward | EPIC to true, RewL / RL | symmetric KL (RewL, RL) | learned reward prefers PREF over GT |",
              "|---|---|---|---|"]
    for r in rows:
        pref = r.get("prefers_pref")
        lines.append(f"| {Path(r['reward']).name} | {_pair(r.get('epic_rewl'), r.get('epic_rl'))} | "
                     f"{_f(r.get('kl'))} | {'-' if pref is None else ('yes' if pref else 'no')} |")
    return "\n".join(lines) + "\n"


def write_table(paths: list[str | os.PathLike], out: str | os.PathLike | None = None) -> str:
    """The report of the reward-eval artifacts at `paths`; with `out`, also written to that file."""
    text = table_markdown(paths)
    if out is not None:
        with atomic_file(out) as f:
            f.write(text)
    return text
