"""Tiny randomly initialised causal LMs and a byte-level tokenizer, for tests and dry runs.

A public helper: `save_tiny_model(DIR)` writes a model folder that every cos verb takes as
`--model DIR`, so a pipeline of cos verbs (or a downstream project's tests) runs in seconds with
no download and no GPU; its outputs are noise. Nothing here downloads anything: the tokenizer
maps each byte to a token (no merges) and the model is a 2-layer Llama (or T5) built from a
config.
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


def tiny_seq2seq(vocab_size: int = 259, seed: int = 0, hidden: int = 32, layers: int = 2,
                 init_std: float = 0.3):
    """A randomly initialised T5 (the architecture of the T0 family) in eval mode; the decoder
    starts from token 0 (pad) and ends at 2 (eos), as the byte tokenizer numbers them."""
    from transformers import T5Config, T5ForConditionalGeneration

    from hrirobust.core.rng import torch_seed

    cfg = T5Config(vocab_size=vocab_size, d_model=hidden, d_kv=hidden // 4, d_ff=2 * hidden,
                   num_layers=layers, num_decoder_layers=layers, num_heads=4,
                   initializer_factor=init_std * 10, pad_token_id=0, eos_token_id=2,
                   decoder_start_token_id=0, tie_word_embeddings=False)
    with torch_seed(seed):
        model = T5ForConditionalGeneration(cfg)
    return model.eval()


def save_tiny_model(path: str | Path, seed: int = 0, chat: bool = True,
                    seq2seq: bool = False) -> Path:
    """Write a tiny model and its tokenizer to `path` in transformers' format (for --model);
    `seq2seq` writes a tiny T5 (no chat template) instead of a Llama."""
    path = Path(path)
    tok = tiny_tokenizer(chat=chat and not seq2seq)
    model = (tiny_seq2seq if seq2seq else tiny_model)(len(tok), seed=seed)
    model.save_pretrained(path)
    tok.save_pretrained(path)
    return path
