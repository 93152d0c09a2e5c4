"""A Table 3.1-shaped markdown report from reward-eval artifacts (`reward-table`).

Rows are learned rewards. Each row gathers: the reward artifact's train/val/test accuracy, its
feature view and its teacher (from the preference set it was fitted on); from a `returns`
evaluation, the learned return, true return and success of PREF (the first data source) and GT
(the second); from an `epic` evaluation against the true reward, the distance on the first
coverage set (reward learning, RewL) and the second (RL); from a `kl` evaluation, the symmetric KL;
from its preference set, the training pairs and the share of them the teacher labelled against
the oracle (thesis Table 3.5). An `epic` evaluation between two learned rewards is not a row's:
it goes to a table of its own (the off-diagonal of thesis Table 3.7), and `plot_figure` draws the
rows in the shape of thesis Fig. 3.12 (test accuracy beside PREF's true return and success).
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


def _prefs_of(reward_art):
    """The preference set a reward was fitted on (its first recorded input of that kind), or None."""
    for inp in reward_art.manifest.get("inputs", {}):
        if is_artifact(inp):
            a = load_artifact(inp)
            if a.kind == PREFS_KIND:
                return a
    return None


def _teacher(prefs) -> str:
    if prefs is None:
        return "?"
    t = prefs.meta.get("teacher", {})
    if t.get("name"):  # what the teacher was, composed kinds included
        return t["name"]
    kind = t.get("kind", "?")
    extra = {"stochastic": "beta", "myopic": "gamma", "mistakes": "mistake_eps",
             "skip": "skip_threshold", "equal": "equal_threshold"}.get(kind)
    return f"{kind} ({extra} {t.get(extra)})" if extra else kind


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


def _is_pair(a) -> bool:
    """An `epic` evaluation between two learned rewards (no "true" among its rewards)."""
    return a.meta.get("mode") == "epic" and "true" not in a.meta.get("rewards", [])


def collect_rows(arts: list) -> list[dict]:
    rows: dict[str, dict] = {}
    for a in arts:
        key = None if _is_pair(a) else _row_key(a)
        if key is None:
            continue
        row = rows.setdefault(key, {"reward": key})
        mode, m = a.meta.get("mode"), a.metrics
        data = [Path(d).name for d in a.meta.get("data", [])]
        if mode == "returns" and len(data) >= 2:
            for who, name in (("pref", data[0]), ("gt", data[1])):
                for k in ("learned_return", "true_return", "success", "joint_speed"):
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
            prefs = _prefs_of(r)
            row["teacher"] = _teacher(prefs)
            if prefs is not None:
                row["train_trajectories"] = prefs.metrics.get("train/trajectories")
                row["train_pairs"] = prefs.metrics.get("train/pairs")
                d = prefs.metrics.get("train/disagree_oracle")
                row["mislabelled_pct"] = None if d is None else 100.0 * d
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
         "gt_true_return", "pref_success", "gt_success", "epic_rewl", "epic_rl", "kl", "train_trajectories",
         "train_pairs", "mislabelled_pct", "pref_joint_speed", "gt_joint_speed")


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


def _one(stat, nd=3) -> str:
    """A statistic of the preference set, which a reward's seeds share: its value, with a std only
    where the seeds' sets differ."""
    return _ms(None if stat is None else stat[:2] + ((1,) if stat[1] == 0 else (stat[2],)), nd)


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


def collect_pairs(arts: list, per_seed: bool = False) -> list[dict]:
    """EPIC between two learned rewards (thesis Table 3.7's off-diagonal): one row per (reward A,
    reward B), seeds merged as in `group_seeds` (names and coverage names without their trailing
    -s<seed>): {"a", "b", "seeds", "coverage": {name: (mean, std, n)}}, coverage in the
    evaluations' order (the first is the reward-learning set where the recipes give it first)."""
    strip = (lambda n: n) if per_seed else (lambda n: _SEED.sub("", n))
    groups: dict[tuple, dict] = {}
    for a in arts:
        if not _is_pair(a):
            continue
        for k, v in a.metrics.items():
            if not k.startswith("epic/") or "~" not in k or "@" not in k:
                continue
            names, cov = k[len("epic/"):].split("@", 1)
            na, nb = names.split("~", 1)
            g = groups.setdefault((strip(na), strip(nb)), {"seeds": set(), "coverage": {}})
            g["seeds"].add((na, nb))
            g["coverage"].setdefault(strip(cov), []).append(float(v))
    return [{"a": a, "b": b, "seeds": len(g["seeds"]),
             "coverage": {c: (float(np.mean(v)), float(np.std(v)), len(v)) for c, v in g["coverage"].items()}}
            for (a, b), g in groups.items()]


def table_markdown(paths: list[str | os.PathLike], per_seed: bool = False) -> str:
    """Table 3.1 in the thesis' shape: one row per (reward, mode), mean ± std over its seeds
    (rewards named NAME-s0, NAME-s1, ... are seeds of NAME), the thesis' row of the env beside;
    then EPIC and KL, the preference sets (pairs, mislabelled share: thesis Table 3.5) and, where
    given, EPIC between learned rewards (Table 3.7); `per_seed`: one row per reward artifact."""
    arts = find_evals(paths)
    rows = group_seeds(collect_rows(arts), per_seed)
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
    lines += ["", "| reward | teacher | training trajectories | training pairs | labels against the oracle, % |",
              "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['reward']} | {r['teacher']} | {_one(r['train_trajectories'], 0)} | "
                     f"{_one(r['train_pairs'], 0)} | {_one(r['mislabelled_pct'])} |")
    if any(r["pref_joint_speed"] or r["gt_joint_speed"] for r in rows):  # Reacher: Fig. 3.2a's spinning arm
        lines += ["", "| reward | mode | mean joint speed, rad/s (pref / gt) |", "|---|---|---|"]
        for r in rows:
            lines.append(f"| {r['reward']} | {r['mode']} | {_ms(r['pref_joint_speed'])} / {_ms(r['gt_joint_speed'])} |")
    pairs = collect_pairs(arts, per_seed)
    if pairs:
        lines += ["", "| reward A | reward B | seeds | EPIC between them, per coverage |", "|---|---|---|---|"]
        for p in pairs:
            cov = "; ".join(f"{c}: {_ms(v)}" for c, v in p["coverage"].items())
            lines.append(f"| {p['a']} | {p['b']} | {p['seeds']} | {cov} |")
    return "\n".join(lines) + "\n"


def plot_figure(paths: list[str | os.PathLike], out: str | os.PathLike, per_seed: bool = False):
    """Thesis Fig. 3.12's shape: per reward row (mean ± std over its seeds), its test accuracy,
    PREF's true return and PREF's success, GT's mean beside as a dashed line."""
    from hrirobust.core.plots import save_figure, subplots

    rows = group_seeds(collect_rows(find_evals(paths)), per_seed)
    if not rows:
        raise UsageError(f"--eval {', '.join(map(str, paths))}: no learned reward to plot")
    names = [r["reward"] for r in rows]
    x = np.arange(len(rows))
    fig, axes = subplots(1, 3, figsize=(max(9.0, 1.5 * len(rows)), 3.6))
    panels = (("test_acc", None, "test accuracy"), ("pref_true_return", "gt_true_return", "true return (PREF)"),
              ("pref_success", "gt_success", "success (PREF)"))
    for ax, (key, gt, label) in zip(axes, panels):
        mean = [r[key][0] if r[key] else np.nan for r in rows]
        std = [r[key][1] if r[key] else 0.0 for r in rows]
        ax.bar(x, mean, yerr=std, capsize=3, color="tab:blue")
        gts = [r[gt][0] for r in rows if gt and r[gt]]
        if gts:
            ax.axhline(float(np.mean(gts)), color="k", ls="--", lw=1, label="GT")
            ax.legend(loc="best", fontsize=8)
        ax.set_xticks(x, names, rotation=45, ha="right", fontsize=8)
        ax.set_title(label, fontsize=10)
    return save_figure(fig, out, dpi=110)


def write_table(paths: list[str | os.PathLike], out: str | os.PathLike | None = None,
                per_seed: bool = False, plot: str | os.PathLike | None = None) -> str:
    """The report of the reward-eval artifacts at `paths`; with `out`, also written to that file;
    with `plot`, the rows drawn as thesis Fig. 3.12 there."""
    text = table_markdown(paths, per_seed)
    if plot is not None:
        plot_figure(paths, plot, per_seed)
    if out is not None:
        with atomic_file(out) as f:
            f.write(text)
    return text
