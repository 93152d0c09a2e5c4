"""palm-eval documents (their one JSON schema, written and read here) and the tables of them in
the shape of thesis Table 5.1."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hrirobust.core.artifacts import atomic_file, to_csv
from hrirobust.core.errors import UsageError

ORDER = ("palm+adapt", "palm", "palm/no-pred", "palm/no-kl", "palm/frozen", "rma-param", "rma-onehot",
         "mlp", "rnn", "lili", "rili")


EVAL_KIND = "palm-eval"


def write_eval(out: str | Path, doc: dict) -> None:
    """Write a palm-eval document (`palm.evaluate.evaluate_model`) atomically: the whole document
    as `.json`, or one row per member (latents and adaptation reports left out) as `.csv`."""
    out = Path(out)
    with atomic_file(out) as f:
        if out.suffix.lower() == ".csv":
            f.write(to_csv([{k: v for k, v in r.items() if k not in ("latents", "adapt")} for r in doc["members"]]))
        else:
            f.write(json.dumps(doc, indent=1) + "\n")


def read_evals(paths: list[Path]) -> list[dict]:
    """The palm-eval JSON documents at `paths`, each checked to be one (a one-line UsageError)."""
    out = []
    for p in paths:
        hint = "give a palm-eval --out FILE.json"
        if Path(p).is_dir():
            raise UsageError(f"--eval {p} is a directory; {hint}")
        try:
            d = json.loads(Path(p).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise UsageError(f"--eval {p} does not exist; {hint}") from None
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
            raise UsageError(f"--eval {p} is not palm-eval JSON ({type(e).__name__}); {hint}") from None
        if not isinstance(d, dict) or d.get("kind") != EVAL_KIND or not isinstance(d.get("members"), list):
            raise UsageError(f"--eval {p} is not palm-eval JSON; {hint}")
        out.append(d)
    return out


def table_rows(docs: list[dict]) -> list[dict]:
    """One row per method label: normalised reward ID (train split) and OOD (other splits) as mean
    and std over models (seeds; a model's value is its mean over humans), and success."""
    groups: dict[str, dict[str, dict[str, list]]] = {}
    for d in docs:
        where = "id" if d["split"] == "train" else "ood"
        g = groups.setdefault(d["label"], {"id": {}, "ood": {}})
        s = d["summary"]
        g[where].setdefault("norm", []).append(s["normalised_mean"])
        g[where].setdefault("succ", []).append(s["success"])
        g[where].setdefault("expert_succ", []).append(s.get("success_expert", float("nan")))
    rows = []
    labels = sorted(groups, key=lambda k: (ORDER.index(k) if k in ORDER else len(ORDER), k))
    for label in labels:
        row: dict = {"method": label}
        for where in ("id", "ood"):
            v = groups[label][where]
            n = np.asarray(v.get("norm", []), dtype=float)
            row[f"{where}_mean"] = round(float(np.mean(n)), 3) if len(n) else None
            row[f"{where}_std"] = round(float(np.std(n)), 3) if len(n) else None
            row[f"{where}_success"] = round(float(np.mean(v["succ"])), 3) if v.get("succ") else None
            row[f"{where}_seeds"] = len(n)
        rows.append(row)
    return rows


def _cell(mean, std) -> str:
    return "-" if mean is None else f"{mean:.2f} ± {std:.2f}"


def table_markdown(rows: list[dict], title: str = "normalised reward") -> str:
    lines = [f"| method | {title} ID | {title} OOD | success ID | success OOD | seeds |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        succ = ["-" if r[f"{w}_success"] is None else f"{r[f'{w}_success']:.2f}" for w in ("id", "ood")]
        lines.append(f"| {r['method']} | {_cell(r['id_mean'], r['id_std'])} | {_cell(r['ood_mean'], r['ood_std'])} | "
                     f"{succ[0]} | {succ[1]} | {max(r['id_seeds'], r['ood_seeds'])} |")
    return "\n".join(lines) + "\n"
