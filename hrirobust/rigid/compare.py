"""The comparison of thesis Fig. 6.10: one frontier per robot-training method (or several
replicates of each, independent runs of the chain), their AUC (lower is more robust) and the
robots' success with the original synthetic human, beside the thesis' values; orderings by the
bootstrap of one frontier's points, or with replicates by paired tests over them (`compare`)."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from hrirobust.core.errors import UsageError

THESIS = {"vanilla": (0.630, 1.0), "gleave": (0.584, 0.83), "palm": (0.668, 0.95), "robust-gt": (0.473, 1.0)}
"""Fig. 6.10: method -> (AUC, success)."""


def robot_success(spec: str | None) -> float | None:
    """The success a robot records: a robot artifact's `success` metric (rigid-personalize /
    rigid-robustify, sampled actions), or for `POPULATION#member` that member's success with its
    own synthetic human from the population's `members.jsonl` (`eval_success_stochastic`, sampled
    actions as the robots above; `eval_success`, mean actions, where a population has only that).
    None where nothing records it (no artifact, no such member, no such metric)."""
    from hrirobust.core.artifacts import is_artifact, load_artifact
    from hrirobust.humans import POPULATION_KIND
    from hrirobust.humans.partners import parse_partner

    if not spec:
        return None
    path, member = parse_partner(spec, "robot")
    if not is_artifact(path):
        return None
    art = load_artifact(path)
    if member is None:
        v = art.metrics.get("success")
    else:
        if art.kind != POPULATION_KIND:
            return None
        row = next((r for r in art.load_jsonl("members.jsonl") if isinstance(r, dict) and r.get("name") == member), {})
        met = row.get("metrics") or {}
        v = met.get("eval_success_stochastic", met.get("eval_success"))
    return None if v is None else float(v)


BOOTSTRAP = 1000
"""Bootstrap resamples of each frontier's points for the AUC's std and the orderings."""


def canonical_success(frontier: dict) -> float | None:
    """The success rate of the frontier's canonical data when that rollout is of the frontier's own
    robot (`pair-rollout --robot ROBOT --human SYNTHETIC`): the robot's success with the synthetic
    human; None otherwise (e.g. Robust GT on the vanilla robot's canonical data)."""
    from hrirobust.core.artifacts import is_artifact, load_artifact

    path, robot = frontier["config"].get("canonical"), frontier["config"].get("robot")
    if not path or not robot or not is_artifact(path):
        return None
    art = load_artifact(path)
    if str(art.config.get("robot")) != str(robot):
        return None
    v = art.metrics.get("success_rate")
    return None if v is None else float(v)


def bootstrap_aucs(x: np.ndarray, y: np.ndarray, n: int = BOOTSTRAP, seed: int = 0) -> np.ndarray:
    """(n,) staircase AUCs of the frontier's points resampled with replacement."""
    from hrirobust.rigid.frontier_math import frontier_auc

    if len(x) == 0:
        return np.zeros(n)
    idx = np.random.default_rng(seed).integers(len(x), size=(n, len(x)))
    return np.array([frontier_auc(x[i], y[i]) for i in idx])


def expand_replicates(path: str, what: str = "--frontier") -> list[Path]:
    """`path`, or where it holds a glob pattern (`*`, `?`, `[`) the paths it matches in natural
    order (replicate r2 before r10); a pattern that matches nothing is a usage error."""
    import glob

    if not glob.has_magic(path):
        return [Path(path)]
    found = glob.glob(path)
    if not found:
        raise UsageError(f"{what}: the pattern matches nothing; give FRONTIER_DIR or a pattern of existing frontiers")

    def natural(p: str):
        return [(0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", p)]

    return [Path(p) for p in sorted(found, key=natural)]


def _replicate(name: str, f: dict, success: dict[str, float]) -> dict:
    """One frontier's row before the common range: its points, AUC, success, bootstrap AUCs."""
    from hrirobust.rigid.frontier_math import frontier_auc

    x = np.array([r["naturalness"] for r in f["rows"]])
    y = np.array([r["adversarialness"] for r in f["rows"]])
    s = success.get(name, robot_success(f["config"].get("robot")))
    if s is None:
        s = canonical_success(f)
    return {"x": x, "y": y, "auc": frontier_auc(x, y), "success": s, "boots": bootstrap_aucs(x, y),
            "max_naturalness": round(float(x.max()), 3) if len(x) else 0.0}


def _load_runs(frontiers: Mapping[str, Path | str | Sequence[Path | str]]) -> dict[str, list[dict]]:
    """Each method's frontiers (one, or several replicates), loaded and checked: every method has
    as many replicates, and replicate i of every method normalises over one return range."""
    from hrirobust.rigid.frontier import load_frontier

    paths = {name: [Path(p)] if isinstance(p, (str, Path)) else [Path(q) for q in p] for name, p in frontiers.items()}
    if len({len(v) for v in paths.values()}) > 1:
        raise UsageError("--frontier: every method needs as many replicate frontiers (replicate i of each method shares "
                         "its pair and return range); got " + ", ".join(f"{n} {len(v)}" for n, v in paths.items()))
    loaded = {name: [load_frontier(q, what=f"--frontier {name}=") for q in v] for name, v in paths.items()}
    n_rep = len(next(iter(paths.values()), []))
    for i in range(n_rep):
        ranges = {tuple(runs[i]["meta"].get("return_range") or ()) for runs in loaded.values()}
        if len(ranges) > 1:
            which = "" if n_rep == 1 else (f" (replicate {i + 1}: "
                                           + ", ".join(str(runs[i]["path"]) for runs in loaded.values()) + ")")
            raise UsageError(f"--frontier: the frontiers normalise adversarialness over different return ranges{which}; "
                             "compute them with one return_range")
    return loaded


def compare(frontiers: Mapping[str, Path | str | Sequence[Path | str]], out: str | Path,
            success: dict[str, float] | None = None) -> dict:
    """Write the Markdown table at `out` and the overlaid frontiers at `out` with suffix .png.

    `frontiers` maps a method to its frontier, or to several replicates: independent runs of the
    whole chain (pair, robot, adversaries), replicate i of every method sharing its pair and
    return range. With one each, a row's spread is the bootstrap of its points and an ordering
    holds at P >= 0.95 of the resamples. With several, a row is the mean ± std of its
    replicates' AUCs (and their mean within-run bootstrap std beside it), and an ordering is
    tested on the per-replicate differences paired by replicate (`core.stats.paired_summary`:
    holds iff the mean favours it and the paired t's p < 0.05), since one frontier's bootstrap
    leaves out the pair's, the robot's and the adversaries' seeds (docs/rigid.md).
    """
    from hrirobust.rigid.frontier_math import frontier_auc

    success = dict(success or {})
    loaded = _load_runs(frontiers)
    reps = {name: [_replicate(name, f, success) for f in runs] for name, runs in loaded.items()}
    n_rep = len(next(iter(reps.values()), []))
    # the staircase counts 0 beyond a frontier's most natural point: compare also over the
    # naturalness range every frontier (of a replicate) reaches
    commons = [min((r[i]["max_naturalness"] for r in reps.values()), default=0.0) for i in range(n_rep)]
    for r in reps.values():
        for i, rep in enumerate(r):
            rep["auc_common"] = frontier_auc(rep["x"], rep["y"], upto=commons[i])
    if n_rep > 1:
        return _compare_replicates(reps, commons, out)
    rows, curves, boots = [], {}, {}
    for name, (rep,) in reps.items():
        curves[name], boots[name] = (rep["x"], rep["y"]), rep["boots"]
        t = THESIS.get(name.lower())
        rows.append({"method": name, "auc": round(rep["auc"], 3),
                     "success": None if rep["success"] is None else round(rep["success"], 3),
                     "points": len(rep["x"]), "thesis_auc": t[0] if t else None, "thesis_success": t[1] if t else None,
                     "max_naturalness": round(rep["max_naturalness"], 3), "auc_common": round(rep["auc_common"], 3),
                     "auc_std": round(float(rep["boots"].std()), 3)})
    common = commons[0] if commons else 0.0
    best = min(rows, key=lambda r: r["auc"])["method"] if rows else None
    best_common = min(rows, key=lambda r: r["auc_common"])["method"] if rows else None
    lines = _table(["AUC (lower is more robust; ± bootstrap std)"], f"AUC over naturalness [0, {common:.2f}]", rows,
                   lambda r: [f"{r['auc']:.3f} ± {r['auc_std']:.3f}"])
    lines.append("")
    lines.append(f"Lowest AUC: {best}. Lowest AUC over naturalness [0, {common:.2f}] (the range every frontier "
                 f"reaches): {best_common}.")
    orders = {}
    if len(rows) > 1:
        lines.append("")
        lines.append(f"Orderings (P = share of {BOOTSTRAP} bootstrap resamples of each frontier's points in which "
                     "the first AUC is the lower; holds at P >= 0.95):")
        lines.append("")
        for i, a in enumerate(rows):
            for b in rows[i + 1:]:
                lo, hi = (a, b) if a["auc"] <= b["auc"] else (b, a)
                p = float(np.mean(boots[lo["method"]] < boots[hi["method"]]))
                orders[f"{lo['method']}<{hi['method']}"] = round(p, 3)
                lines.append(f"- {lo['method']} < {hi['method']}: P = {p:.3f} ({'holds' if p >= 0.95 else 'not shown'})")
    out, png = _write(out, lines, curves, "natural-adversarial frontiers")
    return {"out": str(out), "png": str(png), "lowest_auc": best, "lowest_auc_common": best_common,
            "common_naturalness": common, **{f"auc_common_{r['method']}": r["auc_common"] for r in rows},
            **{f"auc_{r['method']}": r["auc"] for r in rows}, **{f"auc_std_{r['method']}": r["auc_std"] for r in rows},
            **{f"success_{r['method']}": r["success"] for r in rows}, **{f"p_{k}": v for k, v in orders.items()}}


def _table(lead: list[str], common: str, rows: list[dict], cells) -> list[str]:
    """The Markdown table of Fig. 6.10: method, the `lead` columns (`cells(row)`), success, points,
    max naturalness, the AUC over the `common` range, the thesis' values; PALM's row says how to
    compute it where it is missing."""
    def cell(v, fmt):
        return "-" if v is None else fmt.format(v)

    header = ["method", *lead, "success", "points", "max naturalness", common, "thesis AUC", "thesis success"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        lines.append("| " + " | ".join([r["method"], *cells(r), cell(r["success"], "{:.2f}"), str(r["points"]),
                                        f"{r['max_naturalness']:.2f}", f"{r['auc_common']:.3f}",
                                        cell(r["thesis_auc"], "{:.3f}"), cell(r["thesis_success"], "{:.2f}")]) + " |")
    if "palm" not in {r["method"].lower() for r in rows}:
        t = THESIS["palm"]
        lines.append("| " + " | ".join(["PALM", "not computed: give --frontier palm=DIR, a rigid-frontier of a palm-model "
                                        "robot", *["-"] * (len(header) - 4), f"{t[0]:.3f}", f"{t[1]:.2f}"]) + " |")
    return lines


def _write(out: str | Path, lines: list[str], curves: dict, title: str) -> tuple[Path, Path]:
    """The table at `out` and the overlaid frontiers beside it (.png), each written atomically."""
    from hrirobust.core.artifacts import atomic_file, atomic_path
    from hrirobust.rigid.frontier import plot_frontiers

    out = Path(out)
    with atomic_file(out) as fh:
        fh.write("\n".join(lines) + "\n")
    png = out.with_suffix(".png")
    with atomic_path(png) as tmp:
        plot_frontiers(curves, tmp, title=title)
    return out, png


def _compare_replicates(reps: dict[str, list[dict]], commons: list[float], out: str | Path) -> dict:
    """`compare` with several replicates per method (see there): rows over replicates, orderings
    paired by replicate."""
    from hrirobust.core.stats import ALPHA, paired_summary

    n_rep = len(commons)
    rows = []
    for name, r in reps.items():
        aucs = np.array([rep["auc"] for rep in r])
        succ = [rep["success"] for rep in r if rep["success"] is not None]
        t = THESIS.get(name.lower())
        rows.append({"method": name, "auc": round(float(aucs.mean()), 3), "auc_std": round(float(aucs.std()), 3),
                     "auc_runs": [round(float(a), 3) for a in aucs],
                     "auc_boot_std": round(float(np.mean([rep["boots"].std() for rep in r])), 3),
                     "success": round(float(np.mean(succ)), 3) if succ else None,
                     "points": sum(len(rep["x"]) for rep in r),
                     "max_naturalness": round(float(np.mean([rep["max_naturalness"] for rep in r])), 3),
                     "auc_common": round(float(np.mean([rep["auc_common"] for rep in r])), 3),
                     "thesis_auc": t[0] if t else None, "thesis_success": t[1] if t else None})
    best = min(rows, key=lambda r: r["auc"])["method"] if rows else None
    best_common = min(rows, key=lambda r: r["auc_common"])["method"] if rows else None

    lines = _table([f"AUC, mean ± std over {n_rep} replicates (lower is more robust)", "per replicate",
                    "within-run bootstrap std"], "AUC over each replicate's common naturalness range", rows,
                   lambda r: [f"{r['auc']:.3f} ± {r['auc_std']:.3f}", ", ".join(f"{a:.3f}" for a in r["auc_runs"]),
                              f"{r['auc_boot_std']:.3f}"])
    lines += ["", f"Lowest mean AUC: {best}. Lowest mean AUC over each replicate's common naturalness range "
                  f"({', '.join(f'[0, {c:.2f}]' for c in commons)}): {best_common}."]
    orders, tests = {}, {}
    if len(rows) > 1:
        lines += ["", "Orderings, paired by replicate (replicate i of every method shares its pair and return range): "
                      "the difference is the worse AUC minus the better; holds iff its mean is positive and the "
                      f"paired t's p < {ALPHA}:", "",
                  "| ordering | difference, mean ± std over replicates | replicates in favour | paired t p | "
                  "sign-flip p | holds |", "|---|---|---|---|---|---|"]
        for i, a in enumerate(rows):
            for b in rows[i + 1:]:
                lo, hi = (a, b) if a["auc"] <= b["auc"] else (b, a)
                test = paired_summary(np.array(hi["auc_runs"]) - np.array(lo["auc_runs"]))
                key = f"{lo['method']}<{hi['method']}"
                orders[key], tests[key] = test["p_t"], test
                lines.append(f"| {lo['method']} < {hi['method']} | {test['diff_mean']:+.3f} ± {test['diff_std']:.3f} | "
                             f"{test['positive']} of {test['n']} | {test['p_t']:.3f} | {test['p_sign_flip']:.3f} | "
                             f"{'yes' if test['holds'] else 'no'} |")
    curves = {}
    for name, r in reps.items():
        curves[f"{name} ({n_rep} replicates pooled)"] = (np.concatenate([rep["x"] for rep in r]),
                                                          np.concatenate([rep["y"] for rep in r]))
    out, png = _write(out, lines, curves, f"natural-adversarial frontiers, {n_rep} replicates' points pooled")
    return {"out": str(out), "png": str(png), "replicates": n_rep, "lowest_auc": best, "lowest_auc_common": best_common,
            "common_naturalness": commons, **{f"auc_common_{r['method']}": r["auc_common"] for r in rows},
            **{f"auc_{r['method']}": r["auc"] for r in rows}, **{f"auc_std_{r['method']}": r["auc_std"] for r in rows},
            **{f"auc_runs_{r['method']}": r["auc_runs"] for r in rows},
            **{f"success_{r['method']}": r["success"] for r in rows}, **{f"p_{k}": v for k, v in orders.items()},
            **{f"holds_{k}": t["holds"] for k, t in tests.items()}}
