"""palm-eval documents (their one JSON schema, written and read here) and the tables of them in
the shape of thesis Table 5.1, with the thesis' orderings tested pairwise over seeds.

Orderings (`ordering_rows`): PALM against every other method and ablation, and PALM + adaptation
(Alg. 4, and with the anchor of `hrirobust.palm.evaluate.AdaptConfig`) against PALM, on the OOD normalised reward. Each pair of models shares a seed (so the same
population, the same evaluation seed and episodes); the difference of their means over the
held-out humans is taken per seed, and reported with the two-sided paired t-test and the
two-sided exact sign-flip test (`hrirobust.core.stats`). An ordering "holds" when the mean
difference is positive and the t-test's p < 0.05, whatever the outcome it is reported.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from hrirobust.core.artifacts import atomic_file, to_csv
from hrirobust.core.errors import UsageError
from hrirobust.core.stats import paired_summary

ORDER = ("palm+adapt", "palm+adapt+anchor", "palm", "palm/no-pred", "palm/no-kl", "palm/frozen", "rma-param", "rma-onehot",
         "mlp", "rnn", "lili", "rili")

EVAL_KIND = "palm-eval"

THESIS_TABLE_5_1 = {  # thesis Table 5.1: OOD normalised reward, mean ± std over 3 seeds
    "columns": ("Reach", "Itch D1", "Itch D2", "Itch D3"),
    "palm+adapt": ((0.43, 0.13), (0.51, 0.08), (0.50, 0.02), (0.29, 0.02)),
    "palm": ((0.38, 0.10), (0.48, 0.08), (0.49, 0.02), (0.26, 0.01)),
    "palm/no-pred": ((0.30, 0.05), (0.50, 0.08), (0.45, 0.02), (0.25, 0.01)),
    "palm/no-kl": ((0.32, 0.08), (0.47, 0.04), (0.46, 0.01), (0.23, 0.02)),
    "palm/frozen": ((0.24, 0.04), (0.21, 0.06), (0.15, 0.07), (0.11, 0.05)),
}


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
    """The palm-eval JSON documents at `paths` (a folder gives its *.json files, each of which
    must be one), each checked to be one (a one-line UsageError)."""
    out = []
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            inside = sorted(p.glob("*.json"))
            if not inside:
                raise UsageError(f"--eval {p} is a folder without palm-eval *.json files; give palm-eval --out FILE.json")
            files += inside
        else:
            files.append(p)
    for p in files:
        hint = "give a palm-eval --out FILE.json"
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


def _ood_by_seed(docs: list[dict]) -> dict[str, dict]:
    """{label: {seed: OOD normalised mean}} (a seed given twice for one label is a UsageError)."""
    out: dict[str, dict] = {}
    for d in docs:
        if d["split"] == "train":
            continue
        per = out.setdefault(d["label"], {})
        seed = d.get("seed")
        if seed in per:
            raise UsageError(f"--eval: two OOD evaluations of {d['label']} with seed {seed}; give one per model")
        per[seed] = d["summary"]["normalised_mean"]
    return out


def check_label(label: str, what: str = "--label") -> str:
    """A row label: letters, digits and - _ . / + (no spaces), not empty; else a UsageError."""
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.+/-]*", label):
        raise UsageError(f"{what} {label!r}: give a name of letters, digits and - _ . / + (e.g. palm-thesis)")
    return label


def parse_orderings(specs: list[str] | None) -> list[tuple[str, str]]:
    """`palm-table --ordering BETTER>WORSE` specs as (better, worse) label pairs."""
    out = []
    for spec in specs or []:
        better, sep, worse = spec.partition(">")
        if not sep or not better.strip() or not worse.strip() or better.strip() == worse.strip():
            raise UsageError(f"--ordering {spec!r}: give BETTER>WORSE, two row labels (e.g. palm-thesis>mlp)")
        out.append((check_label(better.strip(), "--ordering"), check_label(worse.strip(), "--ordering")))
    return out


def ordering_rows(docs: list[dict], extra: list[tuple[str, str]] | None = None) -> list[dict]:
    """The thesis' orderings tested over seeds (see the module docstring), then the `extra`
    (better, worse) pairs asked for (`palm-table --ordering`; each label must have OOD rows): one
    row per pair present in `docs`, with the per-seed differences."""
    ood = _ood_by_seed(docs)
    adapted = ("palm+adapt", "palm+adapt+anchor")
    pairs = [("palm", k) for k in ORDER if k != "palm" and k not in adapted] + [(k, "palm") for k in adapted]
    for a, b in extra or []:
        missing = [x for x in (a, b) if x not in ood]
        if missing:
            raise UsageError(f"--ordering {a}>{b}: no out-of-distribution rows labelled {', '.join(missing)}; "
                             f"labels: {', '.join(sorted(ood))}")
        if (a, b) not in pairs:
            pairs.append((a, b))
    rows = []
    for a, b in pairs:
        if a not in ood or b not in ood:
            continue
        seeds = sorted(set(ood[a]) & set(ood[b]), key=str)
        if not seeds:
            continue
        diff = np.array([ood[a][s] - ood[b][s] for s in seeds], dtype=float)
        test = paired_summary(diff)
        rows.append({"better": a, "worse": b, "seeds": test.pop("n"), **test,
                     "per_seed": {str(s): round(float(v), 4) for s, v in zip(seeds, diff)}})
    return rows


def orderings_markdown(rows: list[dict]) -> str:
    lines = ["| ordering (OOD normalised) | difference, mean ± std over seeds | seeds above | paired t p | "
             "sign-flip p | holds (p < 0.05) |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['better']} > {r['worse']} | {r['diff_mean']:+.3f} ± {r['diff_std']:.3f} | "
                     f"{r['positive']} of {r['seeds']} | {r['p_t']:.3f} | {r['p_sign_flip']:.3f} | "
                     f"{'yes' if r['holds'] else 'no'} |")
    return "\n".join(lines) + "\n"


def table_markdown(rows: list[dict], title: str = "normalised reward") -> str:
    lines = [f"| method | {title} ID | {title} OOD | success ID | success OOD | seeds |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        succ = ["-" if r[f"{w}_success"] is None else f"{r[f'{w}_success']:.2f}" for w in ("id", "ood")]
        lines.append(f"| {r['method']} | {_cell(r['id_mean'], r['id_std'])} | {_cell(r['ood_mean'], r['ood_std'])} | "
                     f"{succ[0]} | {succ[1]} | {max(r['id_seeds'], r['ood_seeds'])} |")
    return "\n".join(lines) + "\n"


def parse_columns(specs: list[str]) -> list[tuple[str, list[Path]]]:
    """`palm-table --column NAME=PATH` specs as (name, [path]); a name given twice adds paths."""
    out: dict[str, list[Path]] = {}
    for spec in specs:
        name, sep, path = spec.partition("=")
        if not sep or not name.strip() or not path.strip():
            raise UsageError(f"--column {spec!r}: give NAME=PATH, a column name and palm-eval JSON files or a "
                             "folder of them (e.g. 'itch D1=runs/pi100/eval')")
        out.setdefault(name.strip(), []).append(Path(path.strip()))
    return list(out.items())


def columns_table(columns: list[tuple[str, list[dict]]]) -> dict:
    """Thesis Table 5.1's layout over several tasks: per method (rows in ORDER) and column, the
    OOD normalised reward (mean, std, seeds), and per column the orderings of `ordering_rows`."""
    per = {name: {r["method"]: r for r in table_rows(docs)} for name, docs in columns}
    labels = sorted({m for rows in per.values() for m in rows},
                    key=lambda k: (ORDER.index(k) if k in ORDER else len(ORDER), k))
    rows = []
    for label in labels:
        row: dict = {"method": label}
        for name, _ in columns:
            r = per[name].get(label)
            row[name] = None if r is None or r["ood_mean"] is None else {
                "mean": r["ood_mean"], "std": r["ood_std"], "seeds": r["ood_seeds"]}
        rows.append(row)
    return {"columns": [name for name, _ in columns], "rows": rows,
            "orderings": {name: ordering_rows(docs) for name, docs in columns}}


def columns_markdown(table: dict) -> str:
    """`columns_table` as markdown: the OOD table, the orderings per column and thesis Table 5.1."""
    names = table["columns"]
    lines = ["| method | " + " | ".join(f"{n} OOD" for n in names) + " |", "|---|" + "---|" * len(names)]
    for r in table["rows"]:
        cells = ["-" if r[n] is None else f"{_cell(r[n]['mean'], r[n]['std'])} ({r[n]['seeds']})" for n in names]
        lines.append(f"| {r['method']} | " + " | ".join(cells) + " |")
    pairs = list(dict.fromkeys((o["better"], o["worse"]) for n in names for o in table["orderings"][n]))
    if pairs:
        lines += ["", "| ordering (OOD) | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        for a, b in pairs:
            cells = []
            for n in names:
                o = next((o for o in table["orderings"][n] if (o["better"], o["worse"]) == (a, b)), None)
                cells.append("-" if o is None else f"{o['diff_mean']:+.3f}, {o['positive']} of {o['seeds']}, "
                                                   f"p {o['p_t']:.2f}{' (holds)' if o['holds'] else ''}")
            lines.append(f"| {a} > {b} | " + " | ".join(cells) + " |")
    th = THESIS_TABLE_5_1
    lines += ["", "| thesis Table 5.1 (OOD, 3 seeds) | " + " | ".join(th["columns"]) + " |",
              "|---|" + "---|" * len(th["columns"])]
    for label, cells in th.items():
        if label != "columns":
            lines.append(f"| {label} | " + " | ".join(_cell(m, s) for m, s in cells) + " |")
    return "\n".join(lines) + "\n"
