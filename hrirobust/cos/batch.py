"""Forward passes over left-padded batches of token sequences, with a KV cache that grows in
place. Shared by generation (generate.py) and teacher-forced scoring (infer.py)."""

from __future__ import annotations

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
    """An empty KV cache of the kind the model builds for itself, whose full-attention layers
    grow in place (`_growing_layer`) instead of re-concatenating every step."""
    from transformers import DynamicCache

    try:
        cache = DynamicCache(config=model.config)
    except TypeError:  # older transformers
        return DynamicCache()
    layers = getattr(cache, "layers", None)
    cls = _growing_layer()
    if cls is not None and isinstance(layers, list):
        from transformers.cache_utils import DynamicLayer

        cache.layers = [cls() if type(layer) is DynamicLayer else layer for layer in layers]
    return cache


_GROWING = None


def _growing_layer():
    """A DynamicLayer that appends into a buffer with spare room (doubling when full) and
    returns views of it. DynamicLayer's torch.cat copies the whole cache at every token, which
    for a batch of many rows costs ~10% of a decoding step on CPU. Results are identical."""
    global _GROWING
    if _GROWING is not None:
        return _GROWING
    try:
        from transformers.cache_utils import DynamicLayer
    except ImportError:
        return None

    class GrowingLayer(DynamicLayer):
        _buf_k = _buf_v = None

        def update(self, key_states, value_states, *args, **kwargs):
            if not self.is_initialized:
                self.lazy_initialization(key_states, value_states)
            n = self.get_seq_length()
            add = key_states.shape[-2]
            buf = self._buf_k
            if buf is None or n + add > buf.shape[-2] or buf.shape[:2] != key_states.shape[:2]:
                cap = max(64, 2 * (n + add))
                bk = key_states.new_empty(key_states.shape[:2] + (cap, key_states.shape[-1]))
                bv = value_states.new_empty(value_states.shape[:2] + (cap, value_states.shape[-1]))
                if n:
                    bk[..., :n, :] = self.keys
                    bv[..., :n, :] = self.values
                self._buf_k, self._buf_v = bk, bv
            self._buf_k[..., n:n + add, :] = key_states
            self._buf_v[..., n:n + add, :] = value_states
            self.keys = self._buf_k[..., :n + add, :]
            self.values = self._buf_v[..., :n + add, :]
            return self.keys, self.values

        def _drop_buffers(self):
            self._buf_k = self._buf_v = None

        def reorder_cache(self, beam_idx):
            super().reorder_cache(beam_idx)
            self._drop_buffers()

        def batch_repeat_interleave(self, repeats):
            super().batch_repeat_interleave(repeats)
            self._drop_buffers()

        def batch_select_indices(self, indices):
            super().batch_select_indices(indices)
            self._drop_buffers()

        def crop(self, tokens_to_remove):
            super().crop(tokens_to_remove)
            self._drop_buffers()

        def reset(self):
            super().reset()
            self._drop_buffers()

    _GROWING = GrowingLayer
    return _GROWING


def _forward_params(model) -> frozenset[str]:
    import inspect

    cached = getattr(model, "_hrirobust_forward_params", None)
    if cached is None:
        cached = frozenset(inspect.signature(model.forward).parameters)
        try:
            model._hrirobust_forward_params = cached
        except AttributeError:
            pass
    return cached


def forward_logits(model, ids, mask, pos, cache=None, keep: int = 1):
    """Logits of the last `keep` positions, (B, keep, V). With `cache`, the cache is extended
    in place by this call's keys and values."""
    params = _forward_params(model)
    kw: dict[str, Any] = {"input_ids": ids, "attention_mask": mask, "position_ids": pos,
                          "use_cache": cache is not None}
    if cache is not None:
        kw["cache" if "cache" in params else "past_key_values"] = cache
    if "logits_to_keep" in params:
        kw["logits_to_keep"] = keep
    elif "num_logits_to_keep" in params:
        kw["num_logits_to_keep"] = keep
    logits = model(**kw).logits
    return logits[:, -keep:]
