"""Batched CoS decoding: every branch of every prompt and lambda in one batch (one concern: the
decoding loop `generate_steered`, its shared rows and KV cache).

For a prompt with K contexts and L lambda settings, each (prompt, lambda) output needs the
base branch (no context, or the contrast) and one branch per context, all fed the tokens that
output's CoS distribution chose. All rows of all outputs advance together, one forward pass
per token, with a KV cache.

* Rows are shared wherever that is exact. Each prompt's branches are prefilled once, not once
  per lambda, and every lambda starts on those rows; a row is copied only when two outputs
  sharing it choose different tokens, because from then on a branch's next-token distribution
  depends on what that lambda generated. (The no-context branch is therefore shared by all
  lambdas of a prompt as long as their continuations agree, not for the whole generation.)
  A branch whose CoS weight is 0 is not computed: lambda = 0 runs only the context branch and
  lambda = -1 only the base branch, exactly as plain decoding would.
* Rows are left-padded; the attention mask hides the padding and position ids count real
  tokens only, so a row computes what it would compute alone (the tests check greedy decoding
  token for token against one prompt and one lambda at a time, and against a no-cache loop).
* Sampling draws one uniform number per output from that output's own generator, seeded from
  (seed, prompt, context, lambda): an output does not depend on what else is in the batch.

`cos.generate` is the verb (cos-generate) around it.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable, Sequence

import torch

from hrirobust.core.errors import UsageError
from hrirobust.cos.batch import (
    decoder_start_id,
    encode,
    forward_logits,
    is_seq2seq,
    left_pad,
    new_cache,
    new_seq2seq_cache,
    select_encoded,
    seq2seq_logits,
)
from hrirobust.cos.steer import Sampling, choose_tokens, cos_logprobs_multi


@dataclasses.dataclass(frozen=True)
class SteerJob:
    """One prompt to steer, as token ids: the base branch and K context branches."""

    base: tuple[int, ...]
    contexts: tuple[tuple[int, ...], ...]
    key: str = ""
    """Identifies the job in the sampling seed."""


@dataclasses.dataclass
class Generation:
    tokens: list[int]
    """Generated token ids, without the end-of-sequence token."""
    logprob: float
    """Sum of the CoS log-probabilities of the chosen tokens (end token included)."""
    finish: str
    """'eos' or 'length'."""


def sample_key(key: str, sample: int) -> str:
    """The seed key of sample `sample` of a job: sample 0 keeps the job's own key, so one
    sample per prompt draws what it drew before --num-samples existed."""
    return key if sample == 0 else f"{key}\x1fsample={sample}"


def output_seed(seed: int, key: str, lam: Sequence[float]) -> int:
    """The seed of the sampling stream of one output (recorded by cos-generate)."""
    return _seed_for(seed, key, lam)


def _seed_for(seed: int, key: str, lam: Sequence[float]) -> int:
    text = f"{seed}|{key}|{','.join(repr(float(x)) for x in lam)}"
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") & ((1 << 63) - 1)


def _lambda_table(lambdas) -> torch.Tensor:
    t = torch.as_tensor(lambdas, dtype=torch.float32)
    if t.dim() == 1:
        t = t[:, None]
    if t.dim() != 2 or t.shape[0] == 0:
        raise ValueError("lambdas must be a non-empty list of numbers or of K-vectors")
    return t  # (L, K)


@torch.inference_mode()
def generate_steered(model, jobs: Sequence[SteerJob], lambdas, sampling: Sampling,
                     max_new_tokens: int, *, eos_ids: frozenset[int] | set[int], pad_id: int,
                     seed: int = 0, max_rows: int = 64, stop_at_eos: bool = True,
                     on_step: Callable[[list[tuple[int, int]], list[list[int]]], None] | None = None,
                     ) -> list[list[Generation]]:
    """Generate under CoS for every job and every lambda setting.

    Args:
        model: a transformers causal LM.
        jobs: prompts as branch token ids; all must have the same number K of contexts.
        lambdas: (L,) numbers when K = 1, or (L, K) lambda vectors.
        sampling: greedy or sampled decoding.
        max_new_tokens: tokens per output at most.
        eos_ids: tokens that end an output (when stop_at_eos).
        pad_id: token used for left padding (masked out).
        seed: base seed of each output's sampling stream.
        max_rows: most rows per forward pass; more outputs run in successive chunks.
        on_step: called after each token with the chunk's (job, lambda) pairs and their tokens.
    Returns:
        result[j][li]: the generation of job j at lambda setting li.
    """
    if not jobs:
        return []
    lam_table = _lambda_table(lambdas)
    k = len(jobs[0].contexts)
    if k == 0 or any(len(j.contexts) != k for j in jobs):
        raise ValueError("every job needs the same number (>= 1) of context branches")
    if lam_table.shape[1] != k:
        raise ValueError(f"lambda vectors have {lam_table.shape[1]} entries for {k} contexts")
    if max_new_tokens < 1:
        raise UsageError(f"--max-new-tokens {max_new_tokens} must be at least 1")
    pairs = [(j, li) for j in range(len(jobs)) for li in range(lam_table.shape[0])]
    per_chunk = max(1, max_rows // (k + 1))
    results: list[list[Generation | None]] = [[None] * lam_table.shape[0] for _ in jobs]
    for start in range(0, len(pairs), per_chunk):
        chunk = pairs[start:start + per_chunk]
        gens = _generate_chunk(model, jobs, chunk, lam_table, sampling, max_new_tokens,
                               eos_ids=frozenset(eos_ids), pad_id=pad_id, seed=seed,
                               stop_at_eos=stop_at_eos, on_step=on_step)
        for (j, li), g in zip(chunk, gens):
            results[j][li] = g
    return results  # type: ignore[return-value]


def _padded_rows(n: int) -> int:
    """Rows to run when `n` are needed. On the CPU, float32 matrix products (MKL) cost about
    as much for 4-7 rows as for 8, and more for 10-15 rows than for 16, so those batches are
    filled up with copies of a row whose outputs are ignored (measured in docs/BENCHMARKS.md)."""
    if 4 <= n < 8:
        return 8
    if 10 <= n < 16:
        return 16
    return n


def _needed_branches(lam: Sequence[float]) -> list[bool]:
    """Which branches a lambda vector uses: CoS = (1 - sum_k w_k) lp_base + sum_k w_k lp_k with
    w_k = 1 + lambda_k, so a branch whose weight is exactly 0 (the base at lambda = 0, the
    context at lambda = -1 when K = 1) is not computed."""
    w = [1.0 + float(x) for x in lam]
    return [1.0 - sum(w) != 0.0] + [wk != 0.0 for wk in w]


def _generate_chunk(model, jobs, chunk, lam_table, sampling, max_new_tokens, *, eos_ids, pad_id,
                    seed, stop_at_eos, on_step) -> list[Generation]:
    """Generate the (job, lambda) outputs of `chunk` together.

    The batch holds *physical rows*, each a (job, branch, token history). Outputs whose tokens
    so far agree share the rows of the branches they have in common: all lambdas of a job
    start on the job's prefilled rows, and a row is copied (in the KV cache too) only when two
    outputs sharing it choose different tokens. Finished outputs leave the batch. A row's
    computation is the same whoever shares it, so this changes no result."""
    device = next(model.parameters()).device
    k = len(jobs[0].contexts)
    nb = k + 1
    n_out = len(chunk)
    needed = [_needed_branches(lam_table[li].tolist()) for _, li in chunk]
    # Prefill each (job, branch) that some output needs, once.
    prefill = sorted({(j, b) for (j, _), need in zip(chunk, needed) for b in range(nb) if need[b]})
    seqs = [(jobs[j].base, *jobs[j].contexts)[b] for j, b in prefill]
    ids, mask, pos = left_pad(seqs, pad_id, device)
    s2s = is_seq2seq(model)
    if s2s:  # the branches are the encoder's inputs; every row decodes from the start token
        encoded = encode(model, ids, mask)
        cache = new_seq2seq_cache(model)
        start_tok = torch.full((len(seqs), 1), decoder_start_id(model), dtype=torch.long,
                               device=device)
        logits = seq2seq_logits(model, encoded, mask, start_tok, cache=cache)[:, -1]
    else:
        cache = new_cache(model)
        logits = forward_logits(model, ids, mask, pos, cache=cache, keep=1)[:, -1]  # (P, V)
    next_pos = pos[:, -1:] + 1  # (P, 1)
    slot = {jb: i for i, jb in enumerate(prefill)}
    row_of = [[slot[(j, b)] if need[b] else -1 for b in range(nb)]
              for (j, _), need in zip(chunk, needed)]

    lam = lam_table[[li for _, li in chunk]].to(device)  # (n_out, K)
    temperature = 1.0 if sampling.greedy else sampling.temperature
    gens = [torch.Generator().manual_seed(_seed_for(seed, jobs[j].key or str(j), lam_table[li].tolist()))
            for j, li in chunk]
    tokens: list[list[int]] = [[] for _ in chunk]
    logprob = [0.0] * n_out
    done = [False] * n_out
    finish = ["length"] * n_out
    active = list(range(n_out))
    n_real = logits.shape[0]
    pad_rows = device.type == "cpu" and logits.dtype == torch.float32
    for step in range(max_new_tokens):
        # Each active output's branch logits; an unused branch borrows a used one's (its
        # weight is 0, so what it holds does not matter, and borrowing keeps CoS exact).
        gather = []
        for o in active:
            r = row_of[o]
            fill = next(x for x in r if x >= 0)
            base = r[0] if r[0] >= 0 else fill
            gather.append([x if x >= 0 else base for x in r])
        rows = logits[torch.tensor(gather, device=device)]  # (A, nb, V)
        lp = cos_logprobs_multi(rows[:, 0], rows[:, 1:], lam[active], temperature)  # (A, V)
        uniforms = None
        if not sampling.greedy:
            uniforms = torch.stack([torch.rand((), generator=gens[o]) for o in active]).to(device)
        nxt = choose_tokens(lp, sampling, uniforms).tolist()
        chosen = lp.gather(1, torch.tensor(nxt, device=device)[:, None]).squeeze(1).tolist()
        still = []
        for o, tok, c in zip(active, nxt, chosen):
            logprob[o] += c
            if stop_at_eos and tok in eos_ids:
                done[o], finish[o] = True, "eos"
            else:
                tokens[o].append(tok)
                still.append(o)
        if on_step is not None:
            on_step(chunk, tokens)
        active = still
        if not active or step == max_new_tokens - 1:
            break
        # New physical rows: one per distinct (old row, chosen token) among active outputs.
        new_index: dict[tuple[int, int], int] = {}
        src, feed = [], []
        for o in active:
            tok = tokens[o][-1]
            for b in range(nb):
                old = row_of[o][b]
                if old < 0:
                    continue
                key = (old, tok)
                if key not in new_index:
                    new_index[key] = len(src)
                    src.append(old)
                    feed.append(tok)
                row_of[o][b] = new_index[key]
        n_real_prev, n_real = n_real, len(src)
        target = _padded_rows(n_real) if pad_rows else n_real
        if target > n_real:  # filler rows that nobody reads, to reach a faster GEMM size
            if src == list(range(n_real)) and n_real == n_real_prev and logits.shape[0] == target:
                src += list(range(n_real, target))  # keep the filler rows where they are
            else:
                src += [src[-1]] * (target - n_real)
            feed += [feed[-1]] * (target - n_real)
        if src != list(range(logits.shape[0])):
            sel = torch.tensor(src, device=device)
            cache.reorder_cache(sel)
            mask, next_pos = mask.index_select(0, sel), next_pos.index_select(0, sel)
            if s2s:
                encoded = select_encoded(encoded, sel)
        inp = torch.tensor(feed, device=device)[:, None]
        if s2s:  # `mask` stays the encoder's: decoder rows are never padded
            logits = seq2seq_logits(model, encoded, mask, inp, cache=cache)[:, -1]
            continue
        mask = torch.cat([mask, torch.ones_like(mask[:, :1])], dim=1)
        logits = forward_logits(model, inp, mask, next_pos, cache=cache, keep=1)[:, -1]
        next_pos = next_pos + 1
    return [Generation(tokens=t, logprob=float(lp_), finish=f)
            for t, lp_, f in zip(tokens, logprob, finish)]
