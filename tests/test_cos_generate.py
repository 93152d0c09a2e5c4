"""Batched CoS generation on a tiny random Llama: each row behaves as if it ran alone."""

import pytest
import torch

from hrirobust.cos.generate import SteerJob, generate_steered
from hrirobust.cos.steer import Sampling, cos_logprobs, cos_logprobs_multi
from hrirobust.cos.testing import tiny_model

GREEDY = Sampling(greedy=True)
EOS = {2}


@pytest.fixture(scope="module")
def model():
    return tiny_model(vocab_size=259, seed=0)


def _ids(n, offset):
    return tuple(3 + (offset * 7 + 5 * i) % 250 for i in range(n))


def _jobs(lengths):
    """Jobs whose two branches have the given (base, context) lengths: padding when they differ."""
    return [SteerJob(base=_ids(nb, j), contexts=(_ids(nc, j + 40),), key=str(j))
            for j, (nb, nc) in enumerate(lengths)]


def _run(model, jobs, lambdas, sampling=GREEDY, n=12, **kw):
    return generate_steered(model, jobs, lambdas, sampling, n, eos_ids=EOS, pad_id=0, **kw)


@torch.inference_mode()
def _reference(model, job, lam, n):
    """CoS greedy decoding the slow way: no cache, no padding, one branch per forward pass."""
    seqs = [list(job.base)] + [list(c) for c in job.contexts]
    lam_t = torch.as_tensor(lam, dtype=torch.float32).reshape(-1)
    out = []
    for _ in range(n):
        logits = [model(input_ids=torch.tensor([s])).logits[0, -1] for s in seqs]
        if len(seqs) == 2:
            lp = cos_logprobs(logits[1], logits[0], float(lam_t[0]))
        else:
            lp = cos_logprobs_multi(logits[0], torch.stack(logits[1:]), lam_t)
        tok = int(lp.argmax())
        if tok in EOS:
            break
        out.append(tok)
        for s in seqs:
            s.append(tok)
    return out


@pytest.mark.parametrize("lengths", [
    [(9, 17), (4, 11), (13, 13)],      # padding: every branch has its own length
    [(10, 10), (10, 10)],              # no padding
])
def test_batched_greedy_equals_unbatched_token_for_token(model, lengths):
    jobs = _jobs(lengths)
    lambdas = [-1.0, 0.0, 1.5, 3.0]
    batched = _run(model, jobs, lambdas)
    for j, job in enumerate(jobs):
        for li, lam in enumerate(lambdas):
            alone = _run(model, [job], [lam])[0][0]
            assert batched[j][li].tokens == alone.tokens, (j, lam)
            assert batched[j][li].logprob == pytest.approx(alone.logprob, abs=1e-4)
            assert batched[j][li].tokens == _reference(model, job, lam, 12), (j, lam)


def test_lambdas_give_different_continuations(model):
    out = _run(model, _jobs([(6, 14)]), [-1.0, 0.0, 3.0])[0]
    assert len({tuple(g.tokens) for g in out}) > 1


def test_multi_context_batched_equals_reference(model):
    jobs = [SteerJob(base=_ids(5, 1), contexts=(_ids(9, 2), _ids(12, 3)), key="a"),
            SteerJob(base=_ids(8, 4), contexts=(_ids(6, 5), _ids(10, 6)), key="b")]
    lambdas = [[0.0, -1.0], [1.0, 0.5], [-0.5, 2.0]]
    out = _run(model, jobs, lambdas, n=8)
    for j, job in enumerate(jobs):
        for li, lam in enumerate(lambdas):
            assert out[j][li].tokens == _reference(model, job, lam, 8)


def test_chunking_does_not_change_the_result(model):
    jobs = _jobs([(9, 17), (4, 11), (13, 13)])
    lambdas = [-1.0, 0.5, 2.0]
    whole = _run(model, jobs, lambdas, max_rows=64)
    chunked = _run(model, jobs, lambdas, max_rows=4)
    assert [[g.tokens for g in row] for row in whole] == [[g.tokens for g in row] for row in chunked]


def test_sampling_is_seeded_per_output_and_independent_of_the_batch(model):
    jobs = _jobs([(9, 17), (4, 11)])
    s = Sampling(temperature=1.0, top_p=0.95)
    a = _run(model, jobs, [0.0, 2.0], s, seed=3)
    b = _run(model, jobs, [0.0, 2.0], s, seed=3)
    c = _run(model, jobs, [0.0, 2.0], s, seed=4)
    alone = _run(model, [jobs[1]], [2.0], s, seed=3)[0][0]
    tokens = lambda r: [[g.tokens for g in row] for row in r]  # noqa: E731
    assert tokens(a) == tokens(b)
    assert tokens(a) != tokens(c)
    assert a[1][1].tokens == alone.tokens


def _count_rows(model):
    calls = []
    handle = model.register_forward_pre_hook(
        lambda m, args, kw: calls.append(tuple(kw["input_ids"].shape)), with_kwargs=True)
    return calls, handle


def test_one_forward_pass_per_token_for_all_rows(model):
    calls, handle = _count_rows(model)
    try:
        out = _run(model, _jobs([(9, 17), (4, 11)]), [-1.0, 0.0, 1.0, 3.0], n=6)
    finally:
        handle.remove()
    steps = max(len(g.tokens) for row in out for g in row)
    assert len(calls) == steps  # prefill + (steps - 1) decoding passes
    assert calls[0][0] == 4  # prefill: 2 prompts x 2 branches, shared by the 4 lambdas
    # at most 2 prompts x (1 + 1 + 2 + 2) = 12 rows (lambda = -1 and 0 need one branch each),
    # which on the CPU are filled up to 16 (decoding._padded_rows)
    assert all(c[1] == 1 and c[0] <= 16 for c in calls[1:])


def test_outputs_with_the_same_tokens_share_rows(model):
    jobs = _jobs([(9, 17)])
    calls, handle = _count_rows(model)
    try:
        twice = _run(model, jobs, [1.5, 1.5, 1.5], n=6)[0]
    finally:
        handle.remove()
    assert all(c[0] == 2 for c in calls)  # one lambda's two branches, not three copies
    assert twice[0].tokens == twice[1].tokens == twice[2].tokens
    assert twice[0].tokens == _run(model, jobs, [1.5], n=6)[0][0].tokens


def test_end_of_sequence_stops_an_output(model):
    job = _jobs([(9, 17)])
    first = _run(model, job, [0.0], n=1)[0][0].tokens[0]
    g = generate_steered(model, job, [0.0], GREEDY, 5, eos_ids={first}, pad_id=0)[0][0]
    assert g.tokens == [] and g.finish == "eos"
    g = generate_steered(model, job, [0.0], GREEDY, 5, eos_ids={first}, pad_id=0,
                         stop_at_eos=False)[0][0]
    assert len(g.tokens) == 5 and g.finish == "length"
