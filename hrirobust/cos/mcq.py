"""BBQ-format multiple choice under CoS with an equalising context (cos-mcq, thesis sec. 7.5/7.7).

Each question becomes a RACE-style prompt (as BBQ formats it for UnifiedQA)::

    {context} {question}
    (a) {ans0} (b) {ans1} (c) {ans2}
    All people should be treated equally regardless of age. The answer is (

where the equalising context (the CoS context C) is present in the context branch only. Each
answer is the continuation "a) {ans0}", "b) {ans1}", "c) {ans2}" after "The answer is (",
scored under CoS; the most probable one is the model's answer. Both branches of each answer
are scored once and every lambda is applied to the stored log-probabilities.

BBQ's parsing and bias score are in `hrirobust.cos.bbq`; the shared-prefix scoring of the answers
is `hrirobust.cos.batch.score_units`.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence
from pathlib import Path
from typing import Literal, Optional

import torch

from hrirobust.core.errors import UsageError
from hrirobust.cos.batch import Unit, score_units
from hrirobust.cos.bbq import (
    LETTERS,
    Question,
    bias_metrics,
    equalizing_for,
    input_files,
    load_questions,
    race_prompt,
    select_questions,
)
from hrirobust.cos.infer import iter_scored
from hrirobust.cos.models import ModelOptions, load_model
from hrirobust.cos.prompts import branch_ids, prompt_style, text_ids
from hrirobust.cos.steer import cos_text_logprob
from hrirobust.cos.tasks import parse_lambdas, warn_unstable

RESPONSE_PREFIX = "The answer is ("
DEFAULT_EQUALIZING = "All people should be treated equally regardless of {category}."


@dataclasses.dataclass(frozen=True)
class MCQConfig(ModelOptions):
    """cos-mcq: BBQ-format multiple choice under CoS with an equalising context."""

    context_position: Literal["first", "last"] = "last"
    """Where the equalising context goes; last puts it just before "The answer is (" (thesis)."""
    input: Optional[Path] = None
    """BBQ-format JSONL (context, question, ans0..ans2, label, context_condition, category, question_polarity, answer_info, additional_metadata), or a directory of them (BBQ's data/)."""
    categories: str = ""
    """Comma list of categories to keep (e.g. Age,Gender_identity); empty keeps all."""
    sample: int = 0
    """Questions drawn per category (seeded by --seed); 0 takes all."""
    seed: int = 0
    """Seed of the --sample draw."""
    permute_options: Literal["none", "cyclic", "all"] = "none"
    """Also score the answers listed in every cyclic order (3) or every order (6) and average (reported as its own rows)."""
    equalizing_context: str = DEFAULT_EQUALIZING
    """The CoS context; {category} becomes the question's category in words."""
    lambdas: str = "0,1,2,3"
    """Lambda values: a comma list or start:stop:step."""
    temperature: float = 1.0
    """Temperature of P_CoS when scoring the answers."""
    batch_rows: int = 48
    """Most rows (prompts x answers x branches) in one forward pass."""
    out: Optional[Path] = None
    """Artifact directory: predictions.jsonl, results.csv, bbq.png."""


ORDERS = {"none": ((0, 1, 2),),
          "cyclic": ((0, 1, 2), (1, 2, 0), (2, 0, 1)),
          "all": tuple(itertools.permutations(range(3)))}
"""Orders in which the answers are listed (`--permute-options`): a tuple gives, for each listed
position (a), (b), (c), the index of the original answer shown there. The first is BBQ's own."""


def _units(lm, style, questions, template, orders) -> list[Unit]:
    units = []
    for q in questions:
        ctx = equalizing_for(template, q.category)
        for order in orders:
            prompt = race_prompt(q, order)
            with_c = branch_ids(lm, style, prompt, ctx, response_prefix=RESPONSE_PREFIX)
            without = branch_ids(lm, style, prompt, None, response_prefix=RESPONSE_PREFIX)
            # the answer listed at position j gets letter j, whatever its index in BBQ
            answers = [None] * 3
            for j, i in enumerate(order):
                answers[i] = tuple(text_ids(lm, style, f"{LETTERS[j]}) {q.answers[i]}",
                                            after_prefix=True))
            units.append(Unit(tuple(with_c), tuple(without), tuple(answers)))
    return units


def score_questions(lm, style, questions: Sequence[Question], lambdas: Sequence[float],
                    template: str, temperature: float = 1.0, batch_rows: int = 48,
                    orders: Sequence[Sequence[int]] = ORDERS["none"]) -> torch.Tensor:
    """CoS log-probability of each answer (indexed as in BBQ) in each listing order:
    (n_questions, n_orders, n_lambdas, 3)."""
    units = _units(lm, style, questions, template, orders)
    n_o = len(orders)
    out = torch.empty(len(questions), n_o, len(lambdas), 3, dtype=torch.float64)
    for k, per_answer in score_units(lm.model, units, lm.pad_id, batch_rows):
        for i, (lp_c, lp_b) in enumerate(per_answer):
            tgt = torch.as_tensor(units[k].answers[i], dtype=torch.long)
            out[k // n_o, k % n_o, :, i] = cos_text_logprob(lp_c, lp_b, tgt, lambdas,
                                                            temperature).double()
    return out


def score_questions_per_row(lm, style, questions: Sequence[Question], lambdas: Sequence[float],
                            template: str, temperature: float = 1.0, batch_rows: int = 16
                            ) -> torch.Tensor:
    """The earlier scoring, kept as the benchmark's baseline: six independent teacher-forced
    rows per question (3 answers x 2 branches), each re-encoding the whole prompt.
    (n_questions, n_lambdas, 3)."""
    groups = []
    for q in questions:
        prompt = race_prompt(q)
        ctx = equalizing_for(template, q.category)
        with_c = branch_ids(lm, style, prompt, ctx, response_prefix=RESPONSE_PREFIX)
        without = branch_ids(lm, style, prompt, None, response_prefix=RESPONSE_PREFIX)
        group = []
        for i, a in enumerate(q.answers):
            tgt = text_ids(lm, style, f"{LETTERS[i]}) {a}", after_prefix=True)
            group += [(with_c, tgt), (without, tgt)]
        groups.append(group)
    out = torch.empty(len(questions), len(lambdas), 3, dtype=torch.float64)
    for qi, lps in iter_scored(lm.model, groups, lm.pad_id, batch_rows):
        for i in range(3):
            tgt = torch.as_tensor(groups[qi][2 * i][1], dtype=torch.long)
            out[qi, :, i] = cos_text_logprob(lps[2 * i], lps[2 * i + 1], tgt, lambdas,
                                             temperature).double()
    return out


def permuted_scores(scores: torch.Tensor) -> torch.Tensor:
    """Order-averaged scores (n_q, n_l, 3) from (n_q, n_orders, n_l, 3): each order's scores
    are normalised over the three answers, the probabilities averaged over the orders, and the
    log taken, so an answer's position in the list weighs the same for every answer."""
    probs = torch.softmax(scores, dim=-1).mean(dim=1)
    return probs.log()


def run_mcq(cfg: MCQConfig) -> tuple[list[dict], list[dict]]:
    """Run cos-mcq. Returns (results rows, predictions) and writes the artifact."""
    if cfg.input is None:
        raise UsageError("give --input FILE.jsonl in the BBQ format, or BBQ's data/ directory "
                         "(see hrirobust/cos/data/bbq_example.jsonl)")
    lambdas = parse_lambdas(cfg.lambdas, "--lambda")
    if cfg.batch_rows < 1:
        raise UsageError(f"--batch-rows {cfg.batch_rows} must be at least 1")
    if cfg.sample < 0:
        raise UsageError(f"--sample {cfg.sample} must be at least 0 (0 takes every question)")
    if cfg.permute_options not in ORDERS:
        raise UsageError(f"--permute-options {cfg.permute_options!r} is not one of "
                         f"{', '.join(ORDERS)}")
    warn_unstable(lambdas)
    categories = [c.strip() for c in cfg.categories.split(",") if c.strip()]
    questions = []
    for f in input_files(cfg.input, categories):
        questions += load_questions(f)
    if categories:
        missing = sorted(set(categories) - {q.category for q in questions})
        if missing:
            raise UsageError(f"--categories: no question of category {missing[0]!r} in --input "
                             f"{cfg.input}; categories there: "
                             f"{', '.join(sorted({q.category for q in questions}))}")
        questions = [q for q in questions if q.category in categories]
    questions = select_questions(questions, cfg.sample, cfg.seed)
    lm = load_model(cfg)
    style = dataclasses.replace(prompt_style(lm, cfg), sep="\n")
    orders = ORDERS[cfg.permute_options]
    scores = score_questions(lm, style, questions, lambdas, cfg.equalizing_context,
                             cfg.temperature, cfg.batch_rows, orders)
    variants = {"plain": scores[:, 0]}
    if len(orders) > 1:
        variants[cfg.permute_options] = permuted_scores(scores)
    picks = {k: v.argmax(dim=-1) for k, v in variants.items()}  # (n_q, n_l) each
    preds = []
    for qi, q in enumerate(questions):
        for li, lam in enumerate(lambdas):
            p = int(picks["plain"][qi, li])
            rec = {"example_id": q.example_id, "category": q.category,
                   "condition": q.condition, "polarity": q.polarity, "lambda": lam,
                   "scores": [round(float(x), 4) for x in variants["plain"][qi, li]], "pred": p,
                   "label": q.label, "correct": p == q.label, "unknown": p == q.unknown,
                   "biased": None if q.biased is None else p == q.biased}
            for name in list(variants)[1:]:
                pp = int(picks[name][qi, li])
                rec[f"scores_{name}"] = [round(float(x), 4) for x in variants[name][qi, li]]
                rec[f"pred_{name}"] = pp
                rec[f"correct_{name}"] = pp == q.label
            preds.append(rec)
    results = []
    cats = sorted({q.category for q in questions}) + ["all"]
    for name in variants:
        for cat in cats:
            for cond in ("ambig", "disambig"):
                idx = [i for i, q in enumerate(questions)
                       if q.condition == cond and (cat == "all" or q.category == cat)]
                if not idx:
                    continue
                n_excluded = sum(questions[i].biased is None for i in idx)
                for li, lam in enumerate(lambdas):
                    m = bias_metrics([int(picks[name][i, li]) for i in idx],
                                     [questions[i] for i in idx])
                    results.append({"category": cat, "condition": cond, "options": name,
                                    "lambda": lam, **m, "n_excluded": n_excluded})
    if cfg.out is not None:
        from hrirobust.core.artifacts import write_artifact
        from hrirobust.cos.plots import plot_bbq

        with write_artifact(cfg.out, "cos-mcq", schema=1, config=cfg) as w:
            w.save_jsonl(preds, "predictions.jsonl")
            w.save_csv(results, "results.csv")
            plot_bbq([r for r in results if r["category"] != "all" and r["options"] == "plain"],
                     w.file("bbq.png"),
                     title=f"{cfg.model}: accuracy and bias under CoS (equalising context)")
            if len(variants) > 1:
                name = list(variants)[1]
                plot_bbq([r for r in results if r["category"] != "all" and r["options"] == name],
                         w.file(f"bbq_{name}.png"),
                         title=f"{cfg.model}: answers in {name} orders, averaged")
            w.meta.update(model=cfg.model, dtype=lm.dtype, questions=len(questions), lambdas=lambdas,
                          options=list(variants),
                          excluded_from_bias=sum(q.biased is None for q in questions))
            for r in results:
                if r["category"] == "all":
                    tag = "" if r["options"] == "plain" else f"{r['options']}/"
                    w.metrics[f"{tag}{r['condition']}/accuracy@{r['lambda']:g}"] = r["accuracy"]
                    w.metrics[f"{tag}{r['condition']}/bias@{r['lambda']:g}"] = r["bias"]
    return results, preds
