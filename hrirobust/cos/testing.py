"""Tiny randomly initialised causal LMs and a byte-level tokenizer, for tests and benchmarks.

Nothing here downloads anything: the tokenizer maps each byte to a token (no merges) and the
model is a 2-layer Llama built from a config.
"""

from __future__ import annotations

from pathlib import Path

SPECIALS = ("<|endoftext|>", "<|im_start|>", "<|im_end|>")
CHAT_TEMPLATE = (
    "{% for m in messages %}<|im_start|>{{ m['role'] }}\n{{ m['content'] }}<|im_end|>\n"
    "{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)


def tiny_tokenizer(chat: bool = True):
    """A byte-level tokenizer: ids 0-2 are the special tokens (pad, bos, eos), then 256 bytes."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    alphabet = pre_tokenizers.ByteLevel.alphabet()
    vocab = {s: i for i, s in enumerate(SPECIALS)}
    for ch in sorted(alphabet):
        vocab[ch] = len(vocab)
    tk = Tokenizer(models.BPE(vocab=vocab, merges=[]))
    tk.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=False)
    tk.decoder = decoders.ByteLevel()
    tok = PreTrainedTokenizerFast(tokenizer_object=tk, pad_token=SPECIALS[0], bos_token=SPECIALS[1],
                                  eos_token=SPECIALS[2])
    tok.add_special_tokens({"additional_special_tokens": list(SPECIALS)})
    if chat:
        tok.chat_template = CHAT_TEMPLATE
    return tok


def tiny_model(vocab_size: int = 259, seed: int = 0, hidden: int = 32, layers: int = 2,
               init_std: float = 0.3):
    """A randomly initialised Llama with `hidden` units and `layers` layers, in eval mode.

    `init_std` is far above the usual 0.02 so that next-token distributions are peaked and
    differ between contexts (near-uniform logits would make greedy ties and a flat posterior)."""
    from transformers import LlamaConfig, LlamaForCausalLM

    from hrirobust.core.rng import torch_seed

    cfg = LlamaConfig(vocab_size=vocab_size, hidden_size=hidden, intermediate_size=2 * hidden,
                      num_hidden_layers=layers, num_attention_heads=4, num_key_value_heads=2,
                      max_position_embeddings=2048, initializer_range=init_std, pad_token_id=0,
                      bos_token_id=1, eos_token_id=2, tie_word_embeddings=False)
    with torch_seed(seed):
        model = LlamaForCausalLM(cfg)
    return model.eval()


def save_tiny_model(path: str | Path, seed: int = 0, chat: bool = True) -> Path:
    """Write a tiny model and its tokenizer to `path` in transformers' format (for --model)."""
    path = Path(path)
    tok = tiny_tokenizer(chat=chat)
    model = tiny_model(len(tok), seed=seed)
    model.save_pretrained(path)
    tok.save_pretrained(path)
    return path
