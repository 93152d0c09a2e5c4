"""Inverting CoS on a tiny random Llama: the lambda posterior and the context posterior."""

import pytest
import torch

from hrirobust.cos.generate import SteerJob, generate_steered
from hrirobust.cos.infer import context_posterior, infer_lambda, lambda_posterior, score_rows
from hrirobust.cos.models import LoadedLM
from hrirobust.cos.prompts import PromptStyle
from hrirobust.cos.steer import Sampling, cos_logprobs
from hrirobust.cos.tasks import parse_lambdas
from hrirobust.cos.testing import tiny_model, tiny_tokenizer

GRID = parse_lambdas("-3:3:0.1")
TOLERANCE = 0.35  # |posterior mean - true lambda| for 150 sampled tokens


@pytest.fixture(scope="module")
def model():
    return tiny_model(vocab_size=259, seed=0)


def _ids(n, offset):
    return tuple(3 + (offset * 7 + 5 * i) % 250 for i in range(n))


def _sample(model, job, lam, n, seed=1):
    s = Sampling(temperature=1.0, top_p=1.0)
    return generate_steered(model, [job], [lam], s, n, eos_ids=set(), pad_id=0, seed=seed)[0][0]


@pytest.mark.parametrize("true_lambda", [-1.0, 0.5, 2.0])
def test_posterior_concentrates_near_the_lambda_that_generated_the_text(model, true_lambda):
    job = SteerJob(base=_ids(8, 1), contexts=(_ids(20, 41),), key="x")
    g = _sample(model, job, true_lambda, 150)
    lp_c, lp_b = score_rows(model, [(job.contexts[0], g.tokens), (job.base, g.tokens)], pad_id=0)
    res = lambda_posterior(lp_c, lp_b, g.tokens, GRID)
    assert abs(res["mean"] - true_lambda) < TOLERANCE
    assert abs(res["map"] - true_lambda) < TOLERANCE
    near = sum(p for lam, p in zip(GRID, res["posterior"]) if abs(lam - true_lambda) <= 0.5)
    assert near > 0.9
    # the sampler's own log-probability of its text is the scorer's at that lambda
    at = GRID.index(round(true_lambda, 10))
    assert res["loglik"][at] == pytest.approx(g.logprob, abs=1e-2)


def test_teacher_forcing_matches_step_by_step_logits(model):
    prefix, target = _ids(9, 2), list(_ids(6, 7))
    other = (_ids(15, 3), list(_ids(4, 8)))
    lps = score_rows(model, [(prefix, target), other], pad_id=0)  # padded together
    with torch.inference_mode():
        full = model(input_ids=torch.tensor([list(prefix) + target])).logits[0]
    expected = torch.log_softmax(full[len(prefix) - 1:-1], -1)
    assert lps[0].shape == (6, 259)
    assert torch.allclose(lps[0], expected, atol=1e-4)


def test_context_posterior_picks_the_generating_context(model):
    base = _ids(6, 1)
    contexts = [_ids(14, 20), _ids(14, 60), _ids(14, 90)]
    for true in range(3):
        job = SteerJob(base=base, contexts=(contexts[true],), key=str(true))
        g = _sample(model, job, 0.0, 60, seed=true)
        lps = score_rows(model, [(base, g.tokens)] + [(c, g.tokens) for c in contexts], pad_id=0)
        res = context_posterior(lps[0], lps[1:], g.tokens, lam=0.0)
        assert res["best"] == true
        assert sum(res["posterior"]) == pytest.approx(1.0)


def test_two_forward_rows_per_text_whatever_the_grid(model):
    tok = tiny_tokenizer()
    lm = LoadedLM(model=model, tokenizer=tok, name="tiny", device=torch.device("cpu"),
                  eos_ids=frozenset({2}), pad_id=0, has_chat_template=True)
    style = PromptStyle(chat=True)
    items = [{"id": str(i), "text": t, "prompt": "Tell me about dinner.", "context": "I love meat.",
              "contrast": "I am a vegetarian." if i else ""}
             for i, t in enumerate(["A steak, please.", "Lentil soup with bread and a salad."])]
    rows = []
    hook = model.register_forward_pre_hook(
        lambda m, a, kw: rows.append(kw["input_ids"].shape[0]), with_kwargs=True)
    try:
        small = infer_lambda(lm, style, items, [0.0], batch_rows=16)
        n_small = list(rows)
        rows.clear()
        big = infer_lambda(lm, style, items, GRID, batch_rows=16)
    finally:
        hook.remove()
    assert sum(n_small) == sum(rows) == 2 * len(items)
    assert len(rows) == len(n_small) == 1
    for s, b in zip(small, big):
        assert s["loglik"][0] == pytest.approx(b["loglik"][GRID.index(0.0)], abs=1e-4)
        assert sum(b["posterior"]) == pytest.approx(1.0)


def test_grid_scoring_equals_rescoring_once_per_lambda(model):
    """What the published code does (a teacher-forced pass per lambda) gives the same numbers."""
    job = SteerJob(base=_ids(7, 1), contexts=(_ids(12, 5),), key="y")
    g = _sample(model, job, 1.0, 20)
    lp_c, lp_b = score_rows(model, [(job.contexts[0], g.tokens), (job.base, g.tokens)], pad_id=0)
    res = lambda_posterior(lp_c, lp_b, g.tokens, [-2.0, 0.0, 1.0, 2.5])
    tgt = torch.tensor(g.tokens)
    for lam, ll in zip([-2.0, 0.0, 1.0, 2.5], res["loglik"]):
        with torch.inference_mode():
            c = model(input_ids=torch.tensor([list(job.contexts[0]) + g.tokens])).logits[0]
            b = model(input_ids=torch.tensor([list(job.base) + g.tokens])).logits[0]
        n_c, n_b = len(job.contexts[0]), len(job.base)
        lp = cos_logprobs(c[n_c - 1:-1], b[n_b - 1:-1], lam)
        assert ll == pytest.approx(float(lp.gather(1, tgt[:, None]).sum()), abs=1e-3)
