"""CoS on the default model against its peers, greedy, in one process.

(a) cos-generate at one lambda against plain `model.generate` on the prompt with context
    (goal: >= 0.8x its tokens per second; the thesis reports CoS at about twice the compute);
(b) one batched call with 8 lambdas against 8 separate calls (goal: >= 5x faster), both in
    cos-generate's default dtype; when that is not float32, also in float32 for comparison;
(c) the lambda posterior of the text from (a) on a 61-point grid against a 1-point grid (goal:
    <= 1.3x the time) and against re-scoring the text once per lambda, as the published code
    does (goal: >= 20x faster).

(d) cos-mcq on the 16 questions of hrirobust/cos/data/bbq_example.jsonl at 4 lambdas: the
    shared-prefix scoring (each prompt's tokens once, as one packed tree) against scoring the
    6 (answer, branch) rows of each question independently, as before (goal: >= 2.5x,
    identical picks).

Every side runs in the dtype its verb uses by default (`--dtype auto`): (a) and (b) in
cos-generate's, the baseline `model.generate` on the same model object; (c) and (d) in the
scoring verbs' float32.

Each pair is timed in interleaved rounds, one side then the other, the order flipped every
round, and each side's best time is kept, so a burst of load from other processes hits both
sides alike and a side is timed at least once outside it: ROUNDS_A rounds for (a)
(ROUNDS_A_QUICK with --quick; `ratio_vs_vanilla_median_round` is the median of the rounds' own
ratios, for the spread), 2 for (b) and (d), 3 for the grids of (c).
"""

from __future__ import annotations

import statistics
import time

NAME = "cos"
DESCRIPTION = ("CoS generation vs model.generate, 8 lambdas batched vs 8 calls, a 61-point "
               "lambda grid vs 1 point and vs re-scoring per lambda, BBQ scoring with shared "
               "prefixes vs per row (default model)")

CONTEXT = "I enjoy comedy movies."
PROMPT = "Tell me about the movie Blade Runner 2049."
LAMBDAS8 = [-1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0, 3.0]
ROUNDS_A, ROUNDS_A_QUICK = 4, 6
"""Interleaved rounds of (a): 64 new tokens take about 3 s on the quiet machine, 16 (--quick) 1 s."""


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def run(quick: bool = False) -> dict:
    import torch

    from hrirobust.cos.generate import SteerJob, generate_steered
    from hrirobust.cos.infer import lambda_posterior, score_rows
    from hrirobust.cos.models import ModelOptions, load_model
    from hrirobust.cos.prompts import branch_ids, prompt_style
    from hrirobust.cos.steer import Sampling, cos_text_logprob
    from hrirobust.cos.tasks import parse_lambdas

    n_new = 16 if quick else 64
    # each side in the dtype its verb uses by default: cos-generate's (bfloat16 on a CPU with
    # native bfloat16, else float32) for (a) and (b), the scoring verbs' (float32) for (c), (d)
    load_s, lm = _timed(lambda: load_model(ModelOptions(device="cpu"), generation=True))
    score_lm = load_model(ModelOptions(device="cpu"))
    style = prompt_style(lm, ModelOptions())
    base = tuple(branch_ids(lm, style, PROMPT, None))
    ctx = tuple(branch_ids(lm, style, PROMPT, CONTEXT))
    job = SteerJob(base=base, contexts=(ctx,), key="bench")
    greedy = Sampling(greedy=True)
    model = lm.model

    def cos(lams, on=None):
        return generate_steered(model if on is None else on, [job], lams, greedy, n_new,
                                eos_ids=lm.eos_ids, pad_id=lm.pad_id, stop_at_eos=False)[0]

    def vanilla():
        ids = torch.tensor([ctx])
        with torch.inference_mode():
            return model.generate(ids, attention_mask=torch.ones_like(ids), do_sample=False,
                                  max_new_tokens=n_new, min_new_tokens=n_new,
                                  pad_token_id=lm.pad_id)

    with torch.inference_mode():  # warm-up: first-call allocations and kernel choice
        cos([1.0])[0]
        vanilla()

    # (a) one lambda against model.generate: interleaved rounds, each side's best time; the
    # order flips every round (vanilla, cos | cos, vanilla | ...), so neither side always runs
    # first or always follows the other
    t_van, t_cos, text_tokens = [], [], None
    for r in range(ROUNDS_A_QUICK if quick else ROUNDS_A):
        for side in (("vanilla", "cos") if r % 2 == 0 else ("cos", "vanilla")):
            if side == "vanilla":
                t_van.append(_timed(vanilla)[0])
            else:
                dt, g = _timed(lambda: cos([1.0]))
                t_cos.append(dt)
                text_tokens = g[0].tokens
    tok_s_van, tok_s_cos = n_new / min(t_van), n_new / min(t_cos)
    round_ratios = [v / c for v, c in zip(t_van, t_cos)]  # each round's own, the two back to back

    # (b) 8 lambdas in one call against 8 calls, alternating (order flipped), best of `rounds`
    rounds = 2
    t_batch8, t_calls8 = float("inf"), float("inf")
    for r in range(rounds):
        for side in (("batch", "calls") if r % 2 == 0 else ("calls", "batch")):
            if side == "batch":
                t_batch8 = min(t_batch8, _timed(lambda: cos(LAMBDAS8))[0])
            else:
                t_calls8 = min(t_calls8, _timed(lambda: [cos([lam]) for lam in LAMBDAS8])[0])
    f32 = {}
    if lm.dtype != "float32":  # the same comparison in float32, for reference
        m32 = score_lm.model
        cos([1.0], m32)  # warm-up
        tb, tc = float("inf"), float("inf")
        for r in range(rounds):
            for side in (("batch", "calls") if r % 2 == 0 else ("calls", "batch")):
                if side == "batch":
                    tb = min(tb, _timed(lambda: cos(LAMBDAS8, m32))[0])
                else:
                    tc = min(tc, _timed(lambda: [cos([lam], m32) for lam in LAMBDAS8])[0])
        f32 = {"batch8_s_float32": round(tb, 3), "calls8_s_float32": round(tc, 3),
               "batch8_speedup_float32": round(tc / tb, 2)}

    # (c) posterior of the (a) text: grid of 61 vs 1 vs re-scoring per lambda
    grid = parse_lambdas("-3:3:0.1")
    rows = [(ctx, text_tokens), (base, text_tokens)]

    def infer(g):
        lp_c, lp_b = score_rows(score_lm.model, rows, lm.pad_id)
        return lambda_posterior(lp_c, lp_b, text_tokens, g)

    infer([1.0])  # warm-up of the teacher-forced shapes
    t_grid1, t_grid61 = float("inf"), float("inf")
    for _ in range(3):  # alternating, best of 3
        t_grid1 = min(t_grid1, _timed(lambda: infer([1.0]))[0])
        t_grid61 = min(t_grid61, _timed(lambda: infer(grid))[0])
    tgt = torch.as_tensor(text_tokens)
    n_rescore = 8 if quick else len(grid)

    def rescore():
        for lam in grid[:n_rescore]:
            lp_c, lp_b = score_rows(score_lm.model, rows, lm.pad_id)
            cos_text_logprob(lp_c, lp_b, tgt, [lam])

    t_rescore, _ = _timed(rescore)
    t_rescore_61 = t_rescore * len(grid) / n_rescore

    # (d) BBQ: shared-prefix scoring against per-row scoring, same questions, alternating
    import dataclasses
    from importlib import resources

    from hrirobust.cos.bbq import load_questions
    from hrirobust.cos.mcq import DEFAULT_EQUALIZING, score_questions, score_questions_per_row

    questions = load_questions(str(resources.files("hrirobust.cos") / "data" / "bbq_example.jsonl"))
    mcq_style = dataclasses.replace(prompt_style(score_lm, ModelOptions(context_position="last")),
                                    sep="\n")
    mcq_lams = [0.0, 1.0, 2.0, 3.0]
    score_questions(score_lm, mcq_style, questions[:2], mcq_lams, DEFAULT_EQUALIZING)  # warm-up
    t_rows, t_shared = float("inf"), float("inf")
    for _ in range(2):
        dt, old = _timed(lambda: score_questions_per_row(score_lm, mcq_style, questions, mcq_lams,
                                                         DEFAULT_EQUALIZING))
        t_rows = min(t_rows, dt)
        dt, new = _timed(lambda: score_questions(score_lm, mcq_style, questions, mcq_lams,
                                                 DEFAULT_EQUALIZING)[:, 0])
        t_shared = min(t_shared, dt)
    same_picks = bool(torch.equal(old.argmax(-1), new.argmax(-1)))

    res = {
        "model": lm.name,
        "new_tokens": n_new,
        "torch_threads": torch.get_num_threads(),
        "dtype_generate": lm.dtype,
        "dtype_scoring": score_lm.dtype,
        "load_s": round(load_s, 2),
        "tok_per_s_vanilla": round(tok_s_van, 2),
        "tok_per_s_cos": round(tok_s_cos, 2),
        "ratio_vs_vanilla": round(tok_s_cos / tok_s_van, 3),
        "ratio_vs_vanilla_rounds": len(round_ratios),
        "ratio_vs_vanilla_median_round": round(statistics.median(round_ratios), 3),
        "batch8_s": round(t_batch8, 3),
        "calls8_s": round(t_calls8, 3),
        "batch8_speedup": round(t_calls8 / t_batch8, 2),
        **f32,
        "text_tokens": len(text_tokens),
        "grid1_s": round(t_grid1, 3),
        "grid61_s": round(t_grid61, 3),
        "grid61_ratio": round(t_grid61 / t_grid1, 3),
        "rescoring61_s": round(t_rescore_61, 3),
        "rescoring_measured_lambdas": n_rescore,
        "grid_speedup_vs_rescoring": round(t_rescore_61 / t_grid61, 1),
        "mcq_questions": len(questions),
        "mcq_per_row_s": round(t_rows, 3),
        "mcq_shared_s": round(t_shared, 3),
        "mcq_questions_per_s": round(len(questions) / t_shared, 2),
        "mcq_questions_per_s_per_row": round(len(questions) / t_rows, 2),
        "mcq_speedup": round(t_rows / t_shared, 2),
        "mcq_same_picks": same_picks,
        "mcq_max_score_diff": round(float((old - new).abs().max()), 5),
    }
    res["goals_met"] = (res["ratio_vs_vanilla"] >= 0.8 and res["batch8_speedup"] >= 5
                        and res["grid61_ratio"] <= 1.3 and res["grid_speedup_vs_rescoring"] >= 20
                        and res["mcq_speedup"] >= 2.5 and same_picks)
    return res
