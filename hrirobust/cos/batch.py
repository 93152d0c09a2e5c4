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
