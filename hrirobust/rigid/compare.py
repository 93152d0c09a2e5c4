"""The comparison of thesis Fig. 6.10: one frontier per robot-training method, their AUC (lower is
more robust) and the robots' success with the original synthetic human, beside the thesis' values."""

from __future__ import annotations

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


def compare(frontiers: dict[str, Path], out: str | Path, success: dict[str, float] | None = None) -> dict:
    """Write the Markdown table at `out` and the overlaid frontiers at `out` with suffix .png."""
    from hrirobust.core.artifacts import atomic_file, atomic_path
    from hrirobust.rigid.frontier import load_frontier, plot_frontiers
    from hrirobust.rigid.frontier_math import frontier_auc

    success = dict(success or {})
    loaded = {name: load_frontier(path, what=f"--frontier {name}=") for name, path in frontiers.items()}
    ranges = {tuple(f["meta"].get("return_range") or ()) for f in loaded.values()}
    if len(ranges) > 1:
        raise UsageError("--frontier: the frontiers normalise adversarialness over different return ranges; "
                         "compute them with one return_range")
    rows, curves = [], {}
    for name, f in loaded.items():
        x = np.array([r["naturalness"] for r in f["rows"]])
        y = np.array([r["adversarialness"] for r in f["rows"]])
        curves[name] = (x, y)
        s = success.get(name, robot_success(f["config"].get("robot")))
        if s is None:
            s = canonical_success(f)
        t = THESIS.get(name.lower())
        rows.append({"method": name, "auc": round(frontier_auc(x, y), 3), "success": None if s is None else round(s, 3),
                     "points": len(x), "thesis_auc": t[0] if t else None, "thesis_success": t[1] if t else None,
                     "max_naturalness": round(float(x.max()), 3) if len(x) else 0.0})
    # the staircase counts 0 beyond a frontier's most natural point: compare also over the
    # naturalness range every frontier reaches
    common = min((r["max_naturalness"] for r in rows), default=0.0)
    for r in rows:
        x, y = curves[r["method"]]
        r["auc_common"] = round(frontier_auc(x, y, upto=common), 3)
    boots = {r["method"]: bootstrap_aucs(*curves[r["method"]]) for r in rows}
    for r in rows:
        r["auc_std"] = round(float(boots[r["method"]].std()), 3)
    best = min(rows, key=lambda r: r["auc"])["method"] if rows else None
    best_common = min(rows, key=lambda r: r["auc_common"])["method"] if rows else None
    lines = ["| method | AUC (lower is more robust; ± bootstrap std) | success | points | max naturalness | "
             f"AUC over naturalness [0, {common:.2f}] | thesis AUC | thesis success |",
             "|---|---|---|---|---|---|---|---|"]
    def cell(v, fmt):
        return "-" if v is None else fmt.format(v)

    for r in rows:
        lines.append(f"| {r['method']} | {r['auc']:.3f} ± {r['auc_std']:.3f} | {cell(r['success'], '{:.2f}')} | {r['points']} | "
                     f"{r['max_naturalness']:.2f} | {r['auc_common']:.3f} | "
                     f"{cell(r['thesis_auc'], '{:.3f}')} | {cell(r['thesis_success'], '{:.2f}')} |")
    if "palm" not in {r["method"].lower() for r in rows}:
        t = THESIS["palm"]
        lines.append(f"| PALM | not computed: give --frontier palm=DIR, a rigid-frontier of a palm-model robot "
                     f"| - | - | - | - | {t[0]:.3f} | {t[1]:.2f} |")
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
    out = Path(out)
    with atomic_file(out) as fh:
        fh.write("\n".join(lines) + "\n")
    png = out.with_suffix(".png")
    with atomic_path(png) as tmp:
        plot_frontiers(curves, tmp, title="natural-adversarial frontiers")
    return {"out": str(out), "png": str(png), "lowest_auc": best, "lowest_auc_common": best_common,
            "common_naturalness": common, **{f"auc_common_{r['method']}": r["auc_common"] for r in rows},
            **{f"auc_{r['method']}": r["auc"] for r in rows}, **{f"auc_std_{r['method']}": r["auc_std"] for r in rows},
            **{f"success_{r['method']}": r["success"] for r in rows}, **{f"p_{k}": v for k, v in orders.items()}}
