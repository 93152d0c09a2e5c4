"""CoS log-probabilities as pure functions of the branches' logits, and the decoding choice.

Thesis eq. 7.3, on log-probabilities, renormalised with log-softmax:

    CoS_lambda(x) = (1 + lambda) * log P(x | C, P) - lambda * log P(x | base, P)

where `base` is the empty context (or, for a context pair (C+, C-), the contrast C-).
lambda = 0 gives the context branch, lambda = -1 the base branch; after renormalisation the
distribution is proportional to P_base * (P_C / P_base) ** lambda. With K contexts and K lambdas:

    CoS(x) = log P_base(x) + sum_k (1 + lambda_k) * (log P_k(x) - log P_base(x))

so K = 1 is eq. 7.3 and lambda_k = -1 removes context k. (The published code writes the same
sum with weights w_k = 1 + lambda_k; see docs/cos.md.) Temperature divides the combined
log-probabilities; because each branch is log-softmaxed first, this is the same as dividing
each branch's logits by it, as the published code does.

Nothing here modifies its inputs. Log-probabilities are floored at LOGPROB_FLOOR so that a
token impossible in one branch (-inf) cannot turn into inf - inf for lambda outside [-1, 0].
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import torch

from hrirobust.core.errors import UsageError

LOGPROB_FLOOR = -1e4


def branch_logprobs(logits: torch.Tensor) -> torch.Tensor:
    """log-softmax over the last axis, in float32, floored at LOGPROB_FLOOR (a new tensor)."""
    return torch.log_softmax(logits.float(), dim=-1).clamp_min(LOGPROB_FLOOR)


def _as_lambda(lam, like: torch.Tensor, trailing: int) -> torch.Tensor:
    """`lam` (a number, or a tensor whose shape is a prefix of like.shape[:-trailing]) shaped to
    broadcast against `like`."""
    t = torch.as_tensor(lam, dtype=torch.float32, device=like.device)
    return t.reshape(t.shape + (1,) * (like.dim() - t.dim()))


def cos_logprobs(logits_ctx: torch.Tensor, logits_base: torch.Tensor, lam,
                 temperature: float = 1.0) -> torch.Tensor:
    """CoS next-token log-probabilities (eq. 7.3), normalised over the last axis.

    Args:
        logits_ctx: (..., V) logits of the branch with the context.
        logits_base: (..., V) logits of the branch without it (or with the contrast context).
        lam: a number, or a tensor of shape (N,) (or any prefix of the leading dims) giving
            each leading row its own lambda.
        temperature: > 0; divides the combined log-probabilities.
    Returns:
        (..., V) log-probabilities.
    """
    if logits_ctx.shape != logits_base.shape:
        raise ValueError(f"branch logits differ in shape: {tuple(logits_ctx.shape)} vs "
                         f"{tuple(logits_base.shape)}")
    _check_temperature(temperature)
    lp_c = branch_logprobs(logits_ctx)
    lp_b = branch_logprobs(logits_base)
    lam_t = _as_lambda(lam, lp_c, 1)
    steered = lp_c + lam_t * (lp_c - lp_b)
    return torch.log_softmax(steered / temperature, dim=-1)


def cos_logprobs_multi(logits_base: torch.Tensor, logits_ctx: torch.Tensor, lambdas,
                       temperature: float = 1.0) -> torch.Tensor:
    """CoS with K contexts: log P_base + sum_k (1 + lambda_k)(log P_k - log P_base), normalised.

    Args:
        logits_base: (..., V).
        logits_ctx: (..., K, V), one slice per context.
        lambdas: (K,) or (..., K): lambda of each context (per row when leading dims are given).
        temperature: > 0.
    Returns:
        (..., V) log-probabilities.
    """
    if logits_ctx.shape[:-2] != logits_base.shape[:-1] or logits_ctx.shape[-1] != logits_base.shape[-1]:
        raise ValueError(f"context logits {tuple(logits_ctx.shape)} do not match base logits "
                         f"{tuple(logits_base.shape)} as (..., K, V) against (..., V)")
    _check_temperature(temperature)
    lp_b = branch_logprobs(logits_base)
    lp_k = branch_logprobs(logits_ctx)
    lam = torch.as_tensor(lambdas, dtype=torch.float32, device=lp_b.device)
    weights = (1.0 + lam).unsqueeze(-1)  # (..., K, 1)
    steered = lp_b + (weights * (lp_k - lp_b.unsqueeze(-2))).sum(dim=-2)
    return torch.log_softmax(steered / temperature, dim=-1)


def cos_text_logprob(logits_ctx: torch.Tensor, logits_base: torch.Tensor, targets: torch.Tensor,
                     lambdas: Sequence[float] | torch.Tensor, temperature: float = 1.0
                     ) -> torch.Tensor:
    """log P_CoS,lambda(X) = sum_t log CoS_lambda(x_t) for every lambda of a grid at once.

    The two branches are scored once (teacher forcing gives `logits_*` at each position of X);
    the grid is then applied to these stored values, so its size costs no forward pass.

    Args:
        logits_ctx, logits_base: (T, V) logits (or log-probabilities) predicting each x_t.
        targets: (T,) token ids of X.
        lambdas: (G,) grid.
        temperature: > 0.
    Returns:
        (G,) log-probabilities of X, one per lambda.
    """
    if logits_ctx.shape != logits_base.shape or logits_ctx.dim() != 2:
        raise ValueError("cos_text_logprob takes two (T, V) tensors of the same shape")
    if targets.shape != logits_ctx.shape[:1]:
        raise ValueError(f"targets {tuple(targets.shape)} do not match T = {logits_ctx.shape[0]}")
    _check_temperature(temperature)
    lam = torch.as_tensor(lambdas, dtype=torch.float32, device=logits_ctx.device).reshape(-1)
    if lam.numel() == 0:
        return torch.empty(0)
    lp_c = branch_logprobs(logits_ctx)
    a = lp_c / temperature  # (T, V)
    d = (lp_c - branch_logprobs(logits_base)) / temperature
    idx = targets.reshape(-1, 1).to(a.device)
    a_tok = a.gather(1, idx).squeeze(1)  # (T,)
    d_tok = d.gather(1, idx).squeeze(1)
    lse = grid_logsumexp(a, d, lam)  # (G, T)
    return (a_tok + lam.view(-1, 1) * d_tok - lse).sum(dim=1)


def grid_logsumexp(a: torch.Tensor, d: torch.Tensor, lam: torch.Tensor,
                   block_elems: int = 1 << 18) -> torch.Tensor:
    """log sum_v exp(a[t, v] + lam[g] * d[t, v]) for every g and t: (G, T), the CoS
    normaliser at every position for every lambda of a grid.

    The work is G * T * V. It runs in blocks of a few positions, small enough for the CPU
    cache. On an evenly spaced grid (the usual start:stop:step) successive lambdas differ by
    one step delta, so exp(a + (lam + delta) d) = exp(a + lam d) * exp(delta d): within a run
    of lambdas one multiplication and one sum per lambda replace the exp, and every run starts
    again from an exact, max-shifted exp. A run is short enough that delta * (max d - min d)
    times its length stays below RUN_SPREAD nats, so values neither overflow nor lose mass to
    underflow (a token flushed to zero at the start of a run is below e^-87 of the largest and
    can gain at most e^RUN_SPREAD on it); other grids compute each lambda directly."""
    t_all, v = a.shape
    g_all = lam.numel()
    out = torch.empty(g_all, t_all, dtype=a.dtype, device=a.device)
    rows = max(1, min(t_all, block_elems // max(1, v)))
    steps = lam[1:] - lam[:-1]
    even = g_all > 2 and bool((steps > 0).all()) and \
        float(steps.max() - steps.min()) <= 1e-6 * max(1.0, float(steps.abs().max()))
    for t0 in range(0, t_all, rows):
        a_b, d_b = a[t0:t0 + rows], d[t0:t0 + rows]
        if even:
            out[:, t0:t0 + rows] = _lse_even_grid(a_b, d_b, lam, float(steps.mean()))
        else:
            out[:, t0:t0 + rows] = _lse_direct(a_b, d_b, lam, block_elems)
    return out


RUN_SPREAD = 20.0


def _lse_direct(a, d, lam, block_elems):
    n, v = a.shape
    per = max(1, block_elems // max(1, n * v))
    out = torch.empty(lam.numel(), n, dtype=a.dtype, device=a.device)
    for g0 in range(0, lam.numel(), per):
        g = lam[g0:g0 + per].view(-1, 1, 1)
        z = torch.addcmul(a.unsqueeze(0).expand(g.shape[0], n, v), g.expand(-1, n, v), d.unsqueeze(0))
        m = z.amax(dim=-1, keepdim=True)
        out[g0:g0 + per] = z.sub_(m).exp_().sum(dim=-1).log_() + m.squeeze(-1)
    return out


def _lse_even_grid(a, d, lam, delta):
    spread = float(d.max() - d.min()) * delta
    run = 1 if spread <= 0 else int(RUN_SPREAD // spread)
    run = max(1, min(16, run + 1))
    if run == 1:
        return _lse_direct(a, d, lam, 1 << 18)
    ratio = torch.exp(d * delta)  # (n, V)
    out = torch.empty(lam.numel(), a.shape[0], dtype=a.dtype, device=a.device)
    for g0 in range(0, lam.numel(), run):
        z = torch.add(a, d, alpha=float(lam[g0]))
        m = z.amax(dim=-1, keepdim=True)
        w = z.sub_(m).exp_()
        shift = m.squeeze(-1)
        out[g0] = w.sum(dim=-1).log_() + shift
        for g in range(g0 + 1, min(g0 + run, lam.numel())):
            out[g] = w.mul_(ratio).sum(dim=-1).log_() + shift
    return out


def log_posterior(loglik: torch.Tensor) -> torch.Tensor:
    """Normalised log-posterior over a finite set under a uniform prior (eqs. 7.4 and 7.5, with
    the integral over lambda replaced by the sum over the grid)."""
    return loglik - torch.logsumexp(loglik, dim=-1, keepdim=True)


# ---------------------------------------------------------------------------------------------
# Decoding


@dataclasses.dataclass(frozen=True)
class Sampling:
    """How the next token is chosen from the CoS distribution."""

    greedy: bool = False
    """Take the most probable token (temperature, top-p and top-k are then unused)."""
    temperature: float = 0.6
    """> 0; divides the CoS log-probabilities (0.6 in the published runs)."""
    top_p: float = 0.9
    """Nucleus: sample from the smallest set of tokens whose probability reaches top_p (1 = off)."""
    top_k: int = 0
    """Sample from the top_k most probable tokens (0 = off)."""

    def __post_init__(self):
        _check_temperature(self.temperature)
        if not 0.0 < self.top_p <= 1.0:
            raise UsageError(f"--top-p {self.top_p} must be in (0, 1]")
        if self.top_k < 0:
            raise UsageError(f"--top-k {self.top_k} must be >= 0 (0 turns it off)")


def _check_temperature(t: float) -> None:
    if not 0 < t < float("inf"):
        raise UsageError(f"--temperature {t} must be a strictly positive number")


def filter_logprobs(logprobs: torch.Tensor, top_k: int = 0, top_p: float = 1.0) -> torch.Tensor:
    """Keep the top-k tokens and the top-p nucleus (the most probable token always stays),
    renormalised; the rest get -inf. (N, V) -> (N, V), a new tensor."""
    out = logprobs
    if top_k and top_k < logprobs.shape[-1]:
        kth = torch.topk(logprobs, top_k, dim=-1).values[..., -1:]
        out = out.masked_fill(out < kth, float("-inf"))
    if top_p < 1.0:
        sorted_lp, order = torch.sort(out, dim=-1, descending=True)
        probs = sorted_lp.exp()
        before = torch.cumsum(probs, dim=-1) - probs  # mass strictly above each token
        drop_sorted = before >= top_p
        drop_sorted[..., 0] = False
        drop = torch.zeros_like(drop_sorted).scatter(-1, order, drop_sorted)
        out = out.masked_fill(drop, float("-inf"))
    if out is logprobs:
        return logprobs.clone()
    return torch.log_softmax(out, dim=-1)


def choose_tokens(logprobs: torch.Tensor, sampling: Sampling,
                  uniforms: torch.Tensor | None = None) -> torch.Tensor:
    """Next token per row of (N, V) log-probabilities.

    Sampling uses one uniform number per row (inverse CDF), so a row's choice depends only on
    its own distribution and its own random stream, not on the other rows of the batch.
    """
    if sampling.greedy:
        return logprobs.argmax(dim=-1)
    if uniforms is None:
        raise ValueError("sampling needs one uniform number per row")
    lp = filter_logprobs(logprobs, sampling.top_k, sampling.top_p)
    cdf = torch.cumsum(lp.exp(), dim=-1)
    u = uniforms.to(cdf.dtype).reshape(-1, 1) * cdf[:, -1:]
    idx = torch.searchsorted(cdf, u, right=True).clamp_max(lp.shape[-1] - 1)
    # a zero-probability token can only be hit through rounding at the top of the cdf
    idx = torch.where(torch.isfinite(lp.gather(1, idx)), idx, lp.argmax(dim=-1, keepdim=True))
    return idx.squeeze(1)
