"""CoS as pure functions of synthetic logits: eq. 7.3, its special cases, decoding, the grid."""

import math

import pytest
import torch

from hrirobust.core.errors import UsageError
from hrirobust.cos.steer import (
    Sampling,
    choose_tokens,
    cos_logprobs,
    cos_logprobs_multi,
    cos_text_logprob,
    filter_logprobs,
    log_posterior,
)


@pytest.fixture
def logits():
    g = torch.Generator().manual_seed(0)
    ctx = torch.randn(5, 11, generator=g) * 3
    base = torch.randn(5, 11, generator=g) * 3
    return ctx, base


def test_lambda_zero_is_the_context_branch(logits):
    ctx, base = logits
    assert torch.allclose(cos_logprobs(ctx, base, 0.0), torch.log_softmax(ctx, -1), atol=1e-6)


def test_lambda_minus_one_is_the_no_context_branch(logits):
    ctx, base = logits
    assert torch.allclose(cos_logprobs(ctx, base, -1.0), torch.log_softmax(base, -1), atol=1e-6)


@pytest.mark.parametrize("lam", [-2.5, -0.5, 0.7, 3.0])
def test_distribution_is_proportional_to_p_nc_times_ratio_to_the_power(logits, lam):
    """Eq. 7.3 gives P_CoS ∝ P_c * (P_c / P_nc)^lam = P_nc * (P_c / P_nc)^(1 + lam).

    The thesis writes the second form with exponent lam; that reading makes lam = 0 the
    no-context branch, contradicting eq. 7.3 and the two special cases above, so the exponent
    here is 1 + lam (docs/cos.md). With the published code's weight w = 1 + lam it is
    P_nc * (P_c / P_nc)^w exactly."""
    ctx, base = logits
    p_c, p_nc = torch.softmax(ctx.double(), -1), torch.softmax(base.double(), -1)
    expected = p_c * (p_c / p_nc) ** lam
    expected = expected / expected.sum(-1, keepdim=True)
    same = p_nc * (p_c / p_nc) ** (1 + lam)
    assert torch.allclose(expected, same / same.sum(-1, keepdim=True))
    got = cos_logprobs(ctx, base, lam).double().exp()
    assert torch.allclose(got, expected, atol=1e-5)
    assert torch.allclose(got.sum(-1), torch.ones(5, dtype=torch.float64), atol=1e-5)


def test_matches_eq_7_3_on_log_probabilities(logits):
    ctx, base = logits
    lam = 1.7
    raw = (1 + lam) * torch.log_softmax(ctx, -1) - lam * torch.log_softmax(base, -1)
    assert torch.allclose(cos_logprobs(ctx, base, lam), torch.log_softmax(raw, -1), atol=1e-5)


def test_per_row_lambdas_and_temperature(logits):
    ctx, base = logits
    lams = torch.tensor([-1.0, 0.0, 1.0, 2.0, 3.0])
    batch = cos_logprobs(ctx, base, lams, temperature=0.6)
    for i, lam in enumerate(lams.tolist()):
        one = cos_logprobs(ctx[i], base[i], lam, temperature=0.6)
        assert torch.allclose(batch[i], one, atol=1e-6)
    # temperature on the combination equals temperature on each branch's logits
    assert torch.allclose(cos_logprobs(ctx, base, 2.0, temperature=0.5),
                          cos_logprobs(ctx / 0.5, base / 0.5, 2.0), atol=1e-5)


def test_inputs_are_never_modified_in_place(logits):
    ctx, base = logits
    c0, b0 = ctx.clone(), base.clone()
    many = torch.stack([ctx, base, ctx * 0.5], dim=1)
    lp = cos_logprobs(ctx, base, 2.0, temperature=0.7)
    cos_logprobs_multi(base, many, [1.0, -0.5, 2.0])
    cos_text_logprob(ctx, base, torch.arange(5), [-1.0, 0.0, 2.0])
    lp0 = lp.clone()
    filter_logprobs(lp, top_k=3, top_p=0.5)
    choose_tokens(lp, Sampling(temperature=1.0, top_p=0.8, top_k=4), torch.rand(5))
    choose_tokens(lp, Sampling(greedy=True))
    assert torch.equal(ctx, c0) and torch.equal(base, b0) and torch.equal(lp, lp0)


def test_multi_context_with_one_context_is_eq_7_3(logits):
    ctx, base = logits
    for lam in (-1.0, 0.0, 2.0):
        assert torch.allclose(cos_logprobs_multi(base, ctx[:, None], [lam]),
                              cos_logprobs(ctx, base, lam), atol=1e-6)


def test_multi_context_is_the_published_weighted_sum(logits):
    ctx, base = logits
    other = ctx.flip(-1)
    lams = torch.tensor([0.5, -0.3])
    lp_b, lp_1, lp_2 = (torch.log_softmax(t, -1) for t in (base, ctx, other))
    w = 1 + lams  # the published code's weights
    expected = torch.log_softmax(lp_b + w[0] * (lp_1 - lp_b) + w[1] * (lp_2 - lp_b), -1)
    got = cos_logprobs_multi(base, torch.stack([ctx, other], 1), lams)
    assert torch.allclose(got, expected, atol=1e-5)
    # lambda_k = -1 removes context k
    only_first = cos_logprobs_multi(base, torch.stack([ctx, other], 1), [1.0, -1.0])
    assert torch.allclose(only_first, cos_logprobs(ctx, base, 1.0), atol=1e-5)


def test_impossible_tokens_do_not_give_nan():
    ctx = torch.tensor([[0.0, 1.0, float("-inf")]])
    base = torch.tensor([[float("-inf"), 1.0, 0.0]])
    for lam in (-3.0, -1.0, 0.0, 3.0):
        assert torch.isfinite(cos_logprobs(ctx, base, lam).exp()).all()


def test_text_logprob_grid_equals_per_lambda_scoring():
    g = torch.Generator().manual_seed(1)
    ctx, base = torch.randn(7, 13, generator=g) * 2, torch.randn(7, 13, generator=g) * 2
    targets = torch.randint(0, 13, (7,), generator=g)
    grid = [-3.0, -1.0, -0.25, 0.0, 0.5, 2.0]
    got = cos_text_logprob(ctx, base, targets, grid, temperature=0.8)
    for i, lam in enumerate(grid):
        lp = cos_logprobs(ctx, base, lam, temperature=0.8)
        assert math.isclose(float(got[i]), float(lp.gather(1, targets[:, None]).sum()), abs_tol=1e-4)
    post = log_posterior(got).exp()
    assert math.isclose(float(post.sum()), 1.0, abs_tol=1e-6)


def test_greedy_and_sampling_choices():
    lp = torch.log_softmax(torch.tensor([[0.0, 3.0, 1.0, -1.0], [2.0, 0.0, 0.0, 5.0]]), -1)
    assert choose_tokens(lp, Sampling(greedy=True)).tolist() == [1, 3]
    # top-k 1 is greedy whatever the uniform number
    for u in (0.0, 0.5, 0.999):
        s = Sampling(temperature=1.0, top_p=1.0, top_k=1)
        assert choose_tokens(lp, s, torch.full((2,), u)).tolist() == [1, 3]
    # inverse cdf: the uniform number picks the token whose cdf interval holds it
    p = lp[0].exp()
    cdf = torch.cumsum(p, 0)
    s = Sampling(temperature=1.0, top_p=1.0)
    for u in (0.01, float(cdf[0]) + 0.01, float(cdf[1]) + 0.01, 0.999):
        expected = int((cdf <= u).sum())
        assert choose_tokens(lp[:1], s, torch.tensor([u])).item() == expected


def test_top_p_keeps_the_nucleus_only():
    lp = torch.log(torch.tensor([[0.5, 0.3, 0.15, 0.05]]))
    kept = filter_logprobs(lp, top_p=0.75).exp()[0]
    assert kept[2] == 0 and kept[3] == 0
    assert torch.allclose(kept[:2], torch.tensor([0.625, 0.375]))
    assert filter_logprobs(lp, top_p=0.1).exp()[0].tolist() == [1.0, 0.0, 0.0, 0.0]


def test_sampling_arguments_are_checked():
    with pytest.raises(UsageError, match="temperature"):
        Sampling(temperature=0.0)
    with pytest.raises(UsageError, match="top-p"):
        Sampling(top_p=1.5)
    with pytest.raises(UsageError, match="top-k"):
        Sampling(top_k=-1)


@pytest.mark.parametrize("block", [1, 20, 1 << 18])
def test_grid_normaliser_is_blocked_logsumexp(block):
    from hrirobust.cos.steer import grid_logsumexp

    g = torch.Generator().manual_seed(2)
    a, d = torch.randn(5, 13, generator=g), torch.randn(5, 13, generator=g)
    lam = torch.linspace(-3, 3, 7)
    expected = torch.logsumexp(a[None] + lam[:, None, None] * d[None], dim=-1)
    assert torch.allclose(grid_logsumexp(a, d, lam, block_elems=block), expected, atol=1e-5)


@pytest.mark.parametrize("scale, floor", [(0.5, False), (3.0, False), (1.0, True)])
def test_even_grid_recurrence_matches_direct_logsumexp(scale, floor):
    """-3:3:0.1 takes the multiply-by-exp(delta d) path; it must agree with exact sums."""
    from hrirobust.cos.steer import branch_logprobs, grid_logsumexp

    g = torch.Generator().manual_seed(3)
    ctx, base = torch.randn(6, 500, generator=g) * scale, torch.randn(6, 500, generator=g) * scale
    if floor:  # tokens impossible in one branch only
        ctx[:, :3] = float("-inf")
        base[:, 3:5] = float("-inf")
    a = branch_logprobs(ctx)
    d = a - branch_logprobs(base)
    lam = torch.tensor([round(-3 + 0.1 * i, 10) for i in range(61)])
    exact = torch.logsumexp(a.double()[None] + lam.double()[:, None, None] * d.double()[None], -1)
    got = grid_logsumexp(a, d, lam)
    assert torch.allclose(got.double(), exact, rtol=1e-6, atol=1e-4)
    assert torch.allclose(grid_logsumexp(a, d, lam.flip(0)).flip(0), got, atol=1e-4)  # direct path
