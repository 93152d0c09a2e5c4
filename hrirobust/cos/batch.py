"""Forward passes over left-padded batches of token sequences, with a KV cache. Shared by
generation (generate.py) and teacher-forced scoring (infer.py)."""

from __future__ import annotations

import functools
import inspect
from typing import Any


def left_pad(seqs, pad_id: int, device=None):
    """(ids, attention_mask, position_ids), each (B, L), for sequences padded on the left.

    Position ids count real tokens only, so a padded row sees the same positions as alone."""
    import torch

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
    import torch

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
