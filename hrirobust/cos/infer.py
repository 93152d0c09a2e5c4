"""CoS as a Bayesian model of text: the posterior over lambda (cos-infer, eq. 7.4) and over
candidate contexts (cos-classify, eq. 7.5).

Both score a text X by teacher forcing: each branch (context, and no context or the contrast)
runs once over prompt + X and keeps the log-softmax at every position of X. The CoS
log-probability of X at any lambda is then a function of these stored tensors
(`steer.cos_text_logprob`), so a 61-point grid costs the same two forward passes per text as a
single lambda. (The published code re-scores the text once per lambda.) The posterior uses a
uniform prior over the grid, so Z is the sum over the grid points.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Optional

import torch

from hrirobust.core.errors import UsageError
from hrirobust.cos.batch import (
    decoder_start_id,
    encode,
    forward_logits,
    is_seq2seq,
    left_pad,
    seq2seq_logits,
)
from hrirobust.cos.batch import right_pad as _right_pad
from hrirobust.cos.models import LoadedLM, ModelOptions, load_model
from hrirobust.cos.prompts import PromptStyle, branch_ids, prompt_style, text_ids
from hrirobust.cos.steer import branch_logprobs, cos_text_logprob, log_posterior
from hrirobust.cos.tasks import (
    check_finite,
    parse_contexts,
    parse_lambdas,
    read_jsonl,
    warn_unstable,
    write_jsonl,
)


@dataclasses.dataclass(frozen=True)
class InferConfig(ModelOptions):
    """cos-infer: the posterior over lambda of texts given a context and a prompt."""

    context: str = ""
    """The context C (C+ when a contrast is given); a JSONL line's own context overrides it."""
    contrast: str = ""
    """Contrast context C-: replaces the no-context branch, so lambda measures C+ against C-."""
    prompt: str = ""
    """The prompt P; a JSONL line's own prompt overrides it."""
    text: str = ""
    """The text X to explain."""
    input: Optional[Path] = None
    """JSONL of texts: fields text, prompt and context (these two may fall back to the flags), contrast, id."""
    grid: str = "-3:3:0.1"
    """Lambda grid: start:stop:step (inclusive) or a comma list."""
    temperature: float = 1.0
    """Temperature of P_CoS when scoring (the published notebook used 0.6)."""
    batch_rows: int = 16
    """Most rows (texts x branches) in one forward pass."""
    out: Optional[Path] = None
    """Artifact directory: posterior.csv, summary.jsonl, posterior.png."""


@dataclasses.dataclass(frozen=True)
class ClassifyConfig(ModelOptions):
    """cos-classify: which candidate context most likely produced each text."""

    contexts: str = ""
    """Candidate contexts: a file with one per line, or inline "C1|C2|..."."""
    prompt: str = ""
    """The prompt P; a JSONL line's own prompt overrides it."""
    text: str = ""
    """The text X to classify."""
    input: Optional[Path] = None
    """JSONL of texts: fields text, prompt (may fall back to the flag), label (optional: a candidate or its index), id."""
    lam: float = -0.5
    """Lambda of CoS for every candidate (-0.5 in the thesis's implicit-hate experiment)."""
    temperature: float = 1.0
    """Temperature of P_CoS when scoring."""
    batch_rows: int = 16
    """Most rows (texts x branches) in one forward pass."""
    out: Optional[Path] = None
    """JSONL file with one line per text."""


# ---------------------------------------------------------------------------------------------
# Teacher forcing


@torch.inference_mode()
def score_rows(model, rows: Sequence[tuple[Sequence[int], Sequence[int]]], pad_id: int,
               max_rows: int = 16, max_elems: int = 1 << 26) -> list[torch.Tensor]:
    """Teacher-forced next-token log-probabilities of each (prefix, target) row.

    Rows are left-padded together so that every target ends at the last position; one forward
    pass per chunk returns the logits of the last max(T) positions.
    Returns: per row, (T, V) float32 log-probabilities predicting target[0..T-1].
    """
    device = next(model.parameters()).device
    vocab = model.get_output_embeddings().weight.shape[0]
    order = sorted(range(len(rows)), key=lambda i: len(rows[i][0]) + len(rows[i][1]))
    out: list[torch.Tensor | None] = [None] * len(rows)
    i = 0
    while i < len(order):
        chunk = [order[i]]
        t_max = len(rows[order[i]][1])
        while (i + len(chunk) < len(order) and len(chunk) < max_rows):
            nxt = order[i + len(chunk)]
            t_new = max(t_max, len(rows[nxt][1]))
            if (len(chunk) + 1) * t_new * vocab > max_elems:
                break
            chunk.append(nxt)
            t_max = t_new
        if is_seq2seq(model):  # prefix -> encoder; the target is teacher-forced in the decoder
            ids, mask, _ = left_pad([rows[r][0] for r in chunk], pad_id, device)
            dec = [(decoder_start_id(model), *rows[r][1][:-1]) for r in chunk]
            dec_ids, dec_mask = _right_pad(dec, pad_id, device)
            logits = seq2seq_logits(model, encode(model, ids, mask), mask, dec_ids, dec_mask)
            for b, r in enumerate(chunk):
                out[r] = branch_logprobs(logits[b, :len(rows[r][1])])
            i += len(chunk)
            continue
        seqs = [list(rows[r][0]) + list(rows[r][1])[:-1] for r in chunk]
        ids, mask, pos = left_pad(seqs, pad_id, device)
        logits = forward_logits(model, ids, mask, pos, cache=None, keep=t_max)  # (B, t_max, V)
        for b, r in enumerate(chunk):
            t = len(rows[r][1])
            out[r] = branch_logprobs(logits[b, t_max - t:])
        i += len(chunk)
    return out  # type: ignore[return-value]


def iter_scored(model, groups: Sequence[Sequence[tuple[Sequence[int], Sequence[int]]]],
                pad_id: int, max_rows: int = 16):
    """Yield (index, log-probs of its rows) for each group of rows (e.g. a text's branches),
    scoring whole groups together up to `max_rows` rows a pass: memory is bounded by one pass
    (rows x T x V floats), not by the size of the input."""
    i = 0
    while i < len(groups):
        j, n = i, 0
        while j < len(groups) and (n == 0 or n + len(groups[j]) <= max_rows):
            n += len(groups[j])
            j += 1
        flat = [r for g in groups[i:j] for r in g]
        lps = score_rows(model, flat, pad_id, max_rows=max_rows)
        k = 0
        for gi in range(i, j):
            yield gi, lps[k:k + len(groups[gi])]
            k += len(groups[gi])
        i = j


# ---------------------------------------------------------------------------------------------
# cos-infer


def lambda_posterior(lp_ctx: torch.Tensor, lp_base: torch.Tensor, targets: Sequence[int],
                     grid: Sequence[float], temperature: float = 1.0) -> dict:
    """Posterior over `grid` (uniform prior) for one scored text, with MAP, mean and sd."""
    tgt = torch.as_tensor(list(targets), dtype=torch.long)
    loglik = cos_text_logprob(lp_ctx, lp_base, tgt, grid, temperature).double()
    post = log_posterior(loglik).exp()
    g = torch.as_tensor(list(grid), dtype=torch.float64)
    mean = float((post * g).sum())
    sd = math.sqrt(max(0.0, float((post * (g - mean) ** 2).sum())))
    return {"loglik": loglik.tolist(), "posterior": post.tolist(), "map": float(g[post.argmax()]),
            "mean": mean, "sd": sd}


def _infer_items(cfg: InferConfig) -> list[dict]:
    if cfg.input is not None:
        rows = read_jsonl(cfg.input, required=("text", "prompt", "context"),
                          defaults={"prompt": cfg.prompt, "context": cfg.context},
                          types={"text": str, "prompt": str, "context": str, "contrast": str,
                                 "id": str})
        return [{"id": r.get("id", str(i)), "text": r["text"], "prompt": r["prompt"],
                 "context": r["context"], "contrast": r.get("contrast", cfg.contrast) or ""}
                for i, r in enumerate(rows)]
    missing = [f for f, v in (("--text", cfg.text), ("--context", cfg.context)) if not v]
    if missing:
        raise UsageError(f"give {' and '.join(missing)} (or --input FILE.jsonl with a text per line)")
    return [{"id": "0", "text": cfg.text, "prompt": cfg.prompt, "context": cfg.context,
             "contrast": cfg.contrast}]


def _check_rows(cfg_rows: int) -> None:
    if cfg_rows < 1:
        raise UsageError(f"--batch-rows {cfg_rows} must be at least 1")


def infer_lambda(lm: LoadedLM, style: PromptStyle, items: Sequence[dict], grid: Sequence[float],
                 temperature: float = 1.0, batch_rows: int = 16) -> list[dict]:
    """The lambda posterior of each item (text, prompt, context, contrast): two teacher-forced
    rows per text, whatever the size of the grid."""
    groups, targets = [], []
    for it in items:
        tgt = text_ids(lm, style, it["text"])
        targets.append(tgt)
        groups.append([(branch_ids(lm, style, it["prompt"], it["context"]), tgt),
                       (branch_ids(lm, style, it["prompt"], it["contrast"] or None), tgt)])
    results = []
    for i, (lp_c, lp_b) in iter_scored(lm.model, groups, lm.pad_id, batch_rows):
        res = lambda_posterior(lp_c, lp_b, targets[i], grid, temperature)
        res.update(id=items[i]["id"], n_tokens=len(targets[i]))
        results.append(res)
    return results


def run_infer(cfg: InferConfig) -> tuple[list[dict], list[dict]]:
    """Run cos-infer. Returns (summary per text, posterior rows) and writes the artifact."""
    grid = parse_lambdas(cfg.grid, "--grid")
    _check_rows(cfg.batch_rows)
    items = _infer_items(cfg)
    lm = load_model(cfg)
    style = prompt_style(lm, cfg)
    results = infer_lambda(lm, style, items, grid, cfg.temperature, cfg.batch_rows)
    summary, table = [], []
    for it, res in zip(items, results):
        summary.append({"id": it["id"], "n_tokens": res["n_tokens"], "map": round(res["map"], 6),
                        "mean": round(res["mean"], 4), "sd": round(res["sd"], 4),
                        "context": it["context"], "contrast": it["contrast"],
                        "prompt": it["prompt"], "text": it["text"]})
        for lam, ll, p in zip(grid, res["loglik"], res["posterior"]):
            table.append({"id": it["id"], "lambda": lam, "loglik": round(ll, 6),
                          "posterior": p})
    if cfg.out is not None:
        from hrirobust.core.artifacts import write_artifact
        from hrirobust.cos.plots import plot_lambda_posterior

        with write_artifact(cfg.out, "cos-lambda-posterior", schema=1, config=cfg) as w:
            w.save_csv(table, "posterior.csv")
            w.save_jsonl(summary, "summary.jsonl")
            plot_lambda_posterior(grid, [(s["id"], r["posterior"], s["map"], s["mean"])
                                         for s, r in zip(summary, results)],
                                  w.file("posterior.png"), title=_title(items))
            w.meta.update(model=cfg.model, dtype=lm.dtype, n_texts=len(items),
                          grid_points=len(grid))
            w.metrics.update({f"map/{s['id']}": s["map"] for s in summary})
    return summary, table


def _title(items: Sequence[dict]) -> str:
    c = {it["context"] for it in items}
    n = {it["contrast"] for it in items}
    if len(c) == 1 and len(n) == 1:
        ctx = next(iter(c))
        con = next(iter(n))
        return f"C+ = {ctx!r} vs C- = {con!r}" if con else f"C = {ctx!r}"
    return "lambda posterior"


# ---------------------------------------------------------------------------------------------
# cos-classify


def classify_contexts(lm: LoadedLM, style: PromptStyle, items: Sequence[dict],
                      contexts: Sequence[str], lam: float, temperature: float = 1.0,
                      batch_rows: int = 16) -> list[dict]:
    """Posterior over candidate contexts for each item (eq. 7.5, uniform prior): K + 1
    teacher-forced rows per text (the no-context branch is shared by all candidates)."""
    groups, targets = [], []
    for it in items:
        tgt = text_ids(lm, style, it["text"])
        targets.append(tgt)
        groups.append([(branch_ids(lm, style, it["prompt"], c), tgt) for c in (None, *contexts)])
    out = []
    for i, block in iter_scored(lm.model, groups, lm.pad_id, batch_rows):
        res = context_posterior(block[0], block[1:], targets[i], lam, temperature)
        res.update(id=items[i]["id"], n_tokens=len(targets[i]),
                   prediction=contexts[res["best"]])
        out.append(res)
    return out


def context_posterior(lp_base: torch.Tensor, lp_contexts: Sequence[torch.Tensor],
                      targets: Sequence[int], lam: float, temperature: float = 1.0) -> dict:
    """Posterior over candidate contexts (uniform prior) for one scored text, eq. 7.5."""
    tgt = torch.as_tensor(list(targets), dtype=torch.long)
    loglik = torch.stack([cos_text_logprob(lp, lp_base, tgt, [lam], temperature)[0]
                          for lp in lp_contexts]).double()
    post = log_posterior(loglik).exp()
    return {"loglik": loglik.tolist(), "posterior": post.tolist(), "best": int(post.argmax())}


def _label_index(label, contexts: Sequence[str], where: str) -> int:
    if isinstance(label, int) and not isinstance(label, bool) and 0 <= label < len(contexts):
        return label
    if isinstance(label, str) and label in contexts:
        return list(contexts).index(label)
    raise UsageError(f"{where}: label {label!r} is neither one of the candidate contexts nor "
                     f"an index 0..{len(contexts) - 1}")


def run_classify(cfg: ClassifyConfig) -> tuple[list[dict], dict]:
    """Run cos-classify. Returns (a record per text, summary) and writes cfg.out."""
    if not cfg.contexts:
        raise UsageError('give --contexts FILE (one context per line) or --contexts "C1|C2|..."')
    contexts = parse_contexts(cfg.contexts)
    lam = check_finite(cfg.lam, "--lambda")
    warn_unstable([lam])
    _check_rows(cfg.batch_rows)
    if cfg.input is not None:
        rows = read_jsonl(cfg.input, required=("text", "prompt"), defaults={"prompt": cfg.prompt},
                          types={"text": str, "prompt": str, "id": str})
        items = [{"id": r.get("id", str(i)), "text": r["text"], "prompt": r["prompt"],
                  "label": r.get("label"), "_where": f"--input {cfg.input} line {r['_line']}"}
                 for i, r in enumerate(rows)]
    else:
        if not cfg.text:
            raise UsageError("give --text X (or --input FILE.jsonl with a text per line)")
        items = [{"id": "0", "text": cfg.text, "prompt": cfg.prompt, "label": None, "_where": ""}]
    labels = [None if it["label"] is None else _label_index(it["label"], contexts, it["_where"])
              for it in items]
    lm = load_model(cfg)
    style = prompt_style(lm, cfg)
    results = classify_contexts(lm, style, items, contexts, cfg.lam, cfg.temperature,
                                cfg.batch_rows)
    records = []
    for it, res, lab in zip(items, results, labels):
        rec = {"id": it["id"], "prediction": res["prediction"],
               "posterior": dict(zip(contexts, (round(p, 6) for p in res["posterior"]))),
               "loglik": dict(zip(contexts, (round(v, 4) for v in res["loglik"]))),
               "n_tokens": res["n_tokens"], "lambda": cfg.lam, "text": it["text"],
               "dtype": lm.dtype}
        if lab is not None:
            rec["label"] = contexts[lab]
            rec["correct"] = res["prediction"] == contexts[lab]
        records.append(rec)
    summary: dict = {"texts": len(records), "contexts": len(contexts), "lambda": cfg.lam,
                     "dtype": lm.dtype}
    scored = [r for r in records if "correct" in r]
    if scored:
        summary["accuracy"] = sum(r["correct"] for r in scored) / len(scored)
    if cfg.out is not None:
        write_jsonl(cfg.out, records)
    return records, summary
