"""Forward passes over batches of token sequences: padding, KV caches, seq2seq encoding, and
the teacher-forced scoring of prompts that share prefixes (`score_units`). Shared by generation
(generate.py), teacher-forced scoring (infer.py) and multiple choice (mcq.py)."""

from __future__ import annotations

import dataclasses
import functools
import inspect
from collections.abc import Sequence
from typing import Any

import torch

from hrirobust.cos.steer import branch_logprobs


def left_pad(seqs, pad_id: int, device=None):
    """(ids, attention_mask, position_ids), each (B, L), for sequences padded on the left.

    Position ids count real tokens only, so a padded row sees the same positions as alone."""

    n = max(len(s) for s in seqs)
    ids = torch.full((len(seqs), n), int(pad_id), dtype=torch.long)
    mask = torch.zeros((len(seqs), n), dtype=torch.long)
    for i, s in enumerate(seqs):
        if len(s):
            ids[i, n - len(s):] = torch.as_tensor(list(s), dtype=torch.long)
            mask[i, n - len(s):] = 1
    pos = (mask.cumsum(-1) - 1).clamp_min(0)
    if device is not None:
        ids, mask, pos = ids.to(device), mask.to(device), pos.to(device)
    return ids, mask, pos


def right_pad(seqs, pad_id: int, device=None):
    """(ids, attention_mask), each (B, L), for sequences padded on the right (at least L = 1)."""

    n = max(1, max(len(s) for s in seqs))
    ids = torch.full((len(seqs), n), int(pad_id), dtype=torch.long)
    mask = torch.zeros((len(seqs), n), dtype=torch.long)
    for i, s in enumerate(seqs):
        if len(s):
            ids[i, :len(s)] = torch.as_tensor(list(s), dtype=torch.long)
            mask[i, :len(s)] = 1
    if device is not None:
        ids, mask = ids.to(device), mask.to(device)
    return ids, mask


def new_cache(model):
    """An empty KV cache with the layer kinds the model's config asks for (sliding-window
    layers included). Rows are copied or dropped with its `reorder_cache`."""
    from transformers import DynamicCache

    return DynamicCache(config=model.config)


@functools.cache
def _forward_params(model_class: type) -> frozenset[str]:
    return frozenset(inspect.signature(model_class.forward).parameters)


def forward_logits(model, ids, mask, pos, cache=None, keep: int = 1):
    """Logits of the last `keep` positions, (B, keep, V). With `cache`, the cache is extended
    in place by this call's keys and values."""
    params = _forward_params(type(model))
    kw: dict[str, Any] = {"input_ids": ids, "attention_mask": mask, "position_ids": pos,
                          "use_cache": cache is not None}
    # The keyword names differ between transformers versions and in models with their own code
    # (--trust-remote-code): `past_key_values` became `cache` in transformers 5, and
    # `num_logits_to_keep` became `logits_to_keep` in 4.50.
    if cache is not None:
        kw["cache" if "cache" in params else "past_key_values"] = cache
    if "logits_to_keep" in params:
        kw["logits_to_keep"] = keep
    elif "num_logits_to_keep" in params:
        kw["num_logits_to_keep"] = keep
    logits = model(**kw).logits
    return logits[:, -keep:]


def is_seq2seq(model) -> bool:
    """An encoder-decoder model (T5, T0, BART, ...): both CoS branches go to the encoder."""
    return bool(getattr(getattr(model, "config", None), "is_encoder_decoder", False))


def decoder_start_id(model) -> int:
    cfg = model.config
    start = getattr(cfg, "decoder_start_token_id", None)
    if start is None:
        start = getattr(getattr(model, "generation_config", None), "decoder_start_token_id", None)
    if start is None:
        start = cfg.pad_token_id
    if start is None:
        raise ValueError("the seq2seq model's config has no decoder_start_token_id")
    return int(start)


def encode(model, ids, mask):
    """The encoder's outputs for a padded batch of inputs (a seq2seq model)."""
    return model.get_encoder()(input_ids=ids, attention_mask=mask)


def select_encoded(encoded, sel):
    """Rows `sel` of encoder outputs (a new object; the encoding is shared, not recomputed)."""
    from transformers.modeling_outputs import BaseModelOutput

    return BaseModelOutput(last_hidden_state=encoded.last_hidden_state.index_select(0, sel))


def seq2seq_logits(model, encoded, enc_mask, dec_ids, dec_mask=None, cache=None):
    """Decoder logits (B, T, V) of `dec_ids` given encoder outputs; `cache` (an
    EncoderDecoderCache) is extended in place."""
    params = _forward_params(type(model))
    kw: dict[str, Any] = {"encoder_outputs": encoded, "attention_mask": enc_mask,
                          "decoder_input_ids": dec_ids, "use_cache": cache is not None}
    if dec_mask is not None:
        kw["decoder_attention_mask"] = dec_mask
    if cache is not None:
        kw["cache" if "cache" in params else "past_key_values"] = cache
    return model(**kw).logits


def new_seq2seq_cache(model):
    from transformers import DynamicCache, EncoderDecoderCache

    return EncoderDecoderCache(DynamicCache(config=model.config), DynamicCache(config=model.config))


# --- scoring answers under both branches, each shared prefix once ----------------------------

@dataclasses.dataclass(frozen=True)
class Unit:
    """One prompt to score: its two branches and the continuations of its three answers."""

    with_c: tuple[int, ...]
    without: tuple[int, ...]
    answers: tuple[tuple[int, ...], ...]


def _common_prefix(a: Sequence[int], b: Sequence[int]) -> int:
    n = 0
    for x, y in zip(a, b):
        if x != y:
            break
        n += 1
    return n


@torch.inference_mode()
def score_units(model, units: Sequence[Unit], pad_id: int, max_rows: int = 48):
    """Teacher-forced log-probabilities of each unit's answers in both branches, computing
    each shared prefix once.

    A transformers causal LM with eager or SDPA attention scores each unit as one packed row
    (its shared tokens, each branch's own tokens and the answers once, under a 4-D mask that lets
    each token see only its own prefix: `_score_chunk_packed`); other causal LMs run four passes
    over a KV cache (`_score_chunk_causal`). Either way the scores are those of scoring each
    (branch, answer) row alone. A seq2seq model encodes each branch once and decodes the three
    answers from copies of that encoding.

    Yields (unit index, [(lp_c, lp_b) per answer]), each (T, V) float32.
    """
    per = max(1, max_rows // 6)
    if is_seq2seq(model):
        fn = _score_chunk_seq2seq
    else:
        fn = _score_chunk_packed if _packable(model) else _score_chunk_causal
    for start in range(0, len(units), per):
        chunk = units[start:start + per]
        for k, res in enumerate(fn(model, chunk, pad_id)):
            yield start + k, res


def _score_chunk_causal(model, chunk: Sequence[Unit], pad_id: int):
    """Four passes over one KV cache, each row of a pass continuing a row of the one before:
    (0) the tokens every branch of the chunk shares (a chat template's system prompt and
    header), one row; (1) each prompt's tokens both its branches share, a row per prompt;
    (2) each branch's own tokens, two rows per prompt; (3) the answers but their last token,
    six rows per prompt. Rows are left-padded within a pass (the mask hides the padding,
    position ids count real tokens), so each pass's last position is every row's last token."""
    device = next(model.parameters()).device
    shared = [min(_common_prefix(u.with_c, u.without), len(u.with_c) - 1, len(u.without) - 1)
              for u in chunk]
    if min(shared) < 1:  # nothing shared by some prompt: its branches are run whole in (2)
        shared = [0] * len(chunk)
    first_c = chunk[0].with_c
    common = min([shared[0]] + [min(_common_prefix(first_c, u.with_c), n)
                                for u, n in zip(chunk, shared)])
    cache = new_cache(model)
    state = {"mask": torch.zeros((1, 0), dtype=torch.long, device=device),
             "n": torch.zeros(1, dtype=torch.long, device=device)}

    def run(rows_from, seqs, keep):
        """Continue rows `rows_from` of the previous pass with `seqs`; logits of the last
        `keep` positions, or None when no row has a token."""
        sel = torch.as_tensor(rows_from, dtype=torch.long, device=device)
        if state["mask"].shape[1]:
            cache.reorder_cache(sel)
        state["mask"] = state["mask"].index_select(0, sel)
        state["n"] = state["n"].index_select(0, sel)
        if max(len(x) for x in seqs) == 0:
            return None
        ids, m, p = left_pad(seqs, pad_id, device)
        state["mask"] = torch.cat([state["mask"], m], dim=1)
        logits = forward_logits(model, ids, state["mask"], state["n"][:, None] + p,
                                cache=cache, keep=keep)
        state["n"] = state["n"] + m.sum(-1)
        return logits

    n_u = len(chunk)
    run([0], [first_c[:common]], 1)
    run([0] * n_u, [u.with_c[common:n] for u, n in zip(chunk, shared)], 1)
    suffixes = [seq[n:] for u, n in zip(chunk, shared) for seq in (u.with_c, u.without)]
    first = run([i // 2 for i in range(2 * n_u)], suffixes, 1)[:, -1]  # (2U, V): answer token 1
    answers = [a for u in chunk for _ in range(2) for a in u.answers]
    width = max(len(a) for a in answers) - 1
    rest = run([i // 3 for i in range(6 * n_u)], [a[:-1] for a in answers], max(1, width))
    out = []
    for u in range(n_u):
        res = []
        for a in range(3):
            lps = []
            for b in range(2):
                r = (2 * u + b) * 3 + a
                t = len(answers[r])
                parts = [first[2 * u + b][None]]
                if t > 1:
                    parts.append(rest[r, width - (t - 1):])
                lps.append(branch_logprobs(torch.cat(parts, dim=0)))
            res.append((lps[0], lps[1]))
        out.append(res)
    return out


def _packable(model) -> bool:
    """Whether the model takes a custom 4D attention mask as it is: transformers' own
    classes with eager or SDPA attention do (masking_utils returns a 4D mask unchanged)."""
    impl = getattr(model.config, "_attn_implementation", None)
    return type(model).__module__.startswith("transformers.") and impl in ("sdpa", "eager")


def _score_chunk_packed(model, chunk: Sequence[Unit], pad_id: int):
    """One forward pass per chunk, one row per prompt holding its whole tree of tokens.

    A row holds the tokens both branches share, each branch's own tokens, and under each
    branch its three answers (but their last token), each token attending only to its
    ancestors in that tree (a 4D mask) at its depth in the tree (position ids): the same
    attention, hence the same values, as scoring each (branch, answer) sequence alone, with
    every shared token run once. Each row ends with the tokens whose logits are needed (each
    branch's last token, then its answers), so one `logits_to_keep` serves every row."""
    device = next(model.parameters()).device
    rows, segs, idxs, depths, tails = [], [], [], [], []
    for u in chunk:
        n = min(_common_prefix(u.with_c, u.without), len(u.with_c) - 1, len(u.without) - 1)
        n = max(n, 0)
        pre, suf_c, suf_b = u.with_c[:n], u.with_c[n:], u.without[n:]
        # (segment, index, depth) of each token; segments: 0 shared, 1 context branch,
        # 2 base branch, 3-5 answers under 1, 6-8 answers under 2
        body = [(t, 0, k, k) for k, t in enumerate(pre)]
        body += [(t, 1, k, n + k) for k, t in enumerate(suf_c[:-1])]
        body += [(t, 2, k, n + k) for k, t in enumerate(suf_b[:-1])]
        tail = []
        for b, suf in ((1, suf_c), (2, suf_b)):
            tail.append((suf[-1], b, len(suf) - 1, n + len(suf) - 1))
            for a, ans in enumerate(u.answers):
                tail += [(t, 3 * b + a, k, n + len(suf) + k) for k, t in enumerate(ans[:-1])]
        toks = body + tail
        rows.append([t for t, *_ in toks])
        segs.append([x[1] for x in toks])
        idxs.append([x[2] for x in toks])
        depths.append([x[3] for x in toks])
        tails.append(len(tail))
    width = max(tails)
    length = max(len(r) for r in rows)
    pad = [length - len(r) for r in rows]

    def padded(vals, fill):
        return torch.tensor([[fill] * p + v for p, v in zip(pad, vals)], device=device)

    ids = padded(rows, pad_id)
    seg, idx, pos = padded(segs, -1), padded(idxs, 0), padded(depths, 0)
    si, sj = seg[:, :, None], seg[:, None, :]
    same = (si == sj) & (idx[:, None, :] <= idx[:, :, None]) & (si >= 0)
    shared = (sj == 0) & (si > 0)
    branch = ((sj == 1) & (si >= 3) & (si <= 5)) | ((sj == 2) & (si >= 6))
    eye = torch.eye(length, dtype=torch.bool, device=device)[None]
    allowed = same | shared | branch | (eye & (si < 0))  # padding attends to itself only
    dtype = next(model.parameters()).dtype
    mask = torch.zeros(allowed.shape, dtype=dtype, device=device)
    mask = mask.masked_fill(~allowed, torch.finfo(dtype).min)[:, None]  # (U, 1, L, L)
    logits = forward_logits(model, ids, mask, pos, cache=None, keep=width)  # (U, width, V)
    out = []
    for u, unit in enumerate(chunk):
        lp = branch_logprobs(logits[u, width - tails[u]:])  # this row's tail, in order
        k, res = 0, []
        per_branch = []
        for _ in range(2):
            first = lp[k]
            k += 1
            answers = []
            for ans in unit.answers:
                answers.append(torch.cat([first[None], lp[k:k + len(ans) - 1]], dim=0))
                k += len(ans) - 1
            per_branch.append(answers)
        for a in range(3):
            res.append((per_branch[0][a], per_branch[1][a]))
        out.append(res)
    return out


def _score_chunk_seq2seq(model, chunk: Sequence[Unit], pad_id: int):
    device = next(model.parameters()).device
    ids, mask, _ = left_pad([seq for u in chunk for seq in (u.with_c, u.without)], pad_id, device)
    encoded = encode(model, ids, mask)  # each branch encoded once
    rows = torch.arange(2 * len(chunk), device=device).repeat_interleave(3)
    answers = [a for u in chunk for _ in range(2) for a in u.answers]
    start = decoder_start_id(model)
    dec, dmask = right_pad([(start, *a[:-1]) for a in answers], pad_id, device)
    logits = seq2seq_logits(model, select_encoded(encoded, rows), mask.index_select(0, rows),
                            dec, dmask)
    out = []
    for u in range(len(chunk)):
        res = []
        for a in range(3):
            lp = [branch_logprobs(logits[(2 * u + b) * 3 + a, :len(answers[(2 * u + b) * 3 + a])])
                  for b in range(2)]
            res.append((lp[0], lp[1]))
        out.append(res)
    return out
