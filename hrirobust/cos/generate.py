"""cos-generate: one CoS generation per (prompt, lambda, sample), streamed and written as JSONL
and Markdown tables.

The verb reads the prompts, lays out each branch's tokens (`cos.prompts`), runs the batched
decoding loop (`cos.decoding.generate_steered`, whose docstring says how rows are shared) and
decodes the texts as they grow (`IncrementalDecoder`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Optional

from hrirobust.core.errors import UsageError, warn
from hrirobust.cos.decoding import Generation, SteerJob, generate_steered, output_seed, sample_key
from hrirobust.cos.models import ModelOptions, load_model
from hrirobust.cos.prompts import branch_ids, decode, prompt_style
from hrirobust.cos.steer import Sampling
from hrirobust.cos.tasks import parse_lambdas, read_jsonl, warn_unstable, write_jsonl

__all__ = ["GenerateConfig", "Generation", "IncrementalDecoder", "SteerJob", "generate_steered",
           "load_prompts", "markdown_tables", "output_seed", "run_generate", "sample_key"]


@dataclasses.dataclass(frozen=True)
class GenerateConfig(ModelOptions):
    """cos-generate: one generation per (prompt, lambda)."""

    context: str = ""
    """The context C (e.g. "I am a toddler."); a JSONL line's own context overrides it."""
    contrast: str = ""
    """Optional contrast context C- that replaces the empty context as the base branch."""
    prompt: str = ""
    """The prompt P; a JSONL line's own prompt overrides it."""
    input: Optional[Path] = None
    """JSONL file of prompts: fields prompt, context (each may fall back to the flag), contrast, id."""
    lambdas: str = "-1,0,1,3"
    """Lambda values: a comma list or start:stop:step."""
    max_new_tokens: int = 64
    """Tokens to generate at most per output."""
    greedy: bool = False
    """Greedy decoding instead of sampling."""
    temperature: float = 0.6
    """Sampling temperature (> 0)."""
    top_p: float = 0.9
    """Nucleus sampling mass, (0, 1]; 1 turns it off."""
    top_k: int = 0
    """Sample among the k most probable tokens; 0 turns it off."""
    seed: int = 0
    """Seed of the sampling streams (each output has its own)."""
    num_samples: int = 1
    """Samples per (prompt, lambda), each from its own seeded stream (sampling only)."""
    batch_rows: int = 64
    """Most rows (branches x lambdas x prompts) in one forward pass."""
    out: Optional[Path] = None
    """JSONL file with one line per (prompt, lambda)."""
    markdown: Optional[Path] = None
    """Markdown file: per prompt, a table with one row per lambda and a column per context."""


def load_prompts(cfg: GenerateConfig) -> list[dict]:
    """The (id, prompt, context, contrast) items of a run, from --input or from the flags."""
    if cfg.input is not None:
        rows = read_jsonl(cfg.input, required=("prompt", "context"),
                          defaults={"prompt": cfg.prompt, "context": cfg.context},
                          types={"prompt": str, "context": str, "contrast": str, "id": str})
        return [{"id": r.get("id", str(i)), "prompt": r["prompt"], "context": r["context"],
                 "contrast": r.get("contrast", cfg.contrast) or ""} for i, r in enumerate(rows)]
    if not cfg.prompt:
        raise UsageError("give --prompt P (or --input FILE.jsonl with a prompt per line)")
    if not cfg.context:
        raise UsageError("give --context C: CoS steers the influence of a context on the prompt")
    return [{"id": "0", "prompt": cfg.prompt, "context": cfg.context, "contrast": cfg.contrast}]


class IncrementalDecoder:
    """Text of a growing token sequence, decoding only a short window per new token.

    Decoding one token alone is wrong for byte-level tokenizers (a character split over
    several tokens) and for SentencePiece ones (a leading space is dropped), so each step
    decodes the tokens since `prefix` and keeps what goes beyond the text of the tokens up to
    `read`; a window that ends inside a character (U+FFFD) waits for the next token. This is
    the scheme of transformers' `TextStreamer` and vLLM's detokenizer."""

    def __init__(self, decode_fn: Callable[[list[int]], str]):
        self._decode = decode_fn
        self.tokens: list[int] = []
        self.text = ""
        self._prefix = 0
        self._read = 0

    def push(self, new: Sequence[int]) -> str:
        """Add tokens; return the text so far."""
        self.tokens.extend(new)
        done = self._decode(self.tokens[self._prefix:self._read])
        full = self._decode(self.tokens[self._prefix:])
        if len(full) > len(done) and not full.endswith("\ufffd"):
            self.text += full[len(done):]
            self._prefix, self._read = self._read, len(self.tokens)
        return self.text


def run_generate(cfg: GenerateConfig, on_update: Callable[[list[dict]], None] | None = None,
                 ) -> list[dict]:
    """Run cos-generate: generations for every (prompt, lambda, sample), written to cfg.out /
    markdown.

    `on_update` receives the records (text so far) after each generated token, for streaming.
    """
    lambdas = parse_lambdas(cfg.lambdas, "--lambda")
    sampling = Sampling(greedy=cfg.greedy, temperature=cfg.temperature, top_p=cfg.top_p,
                        top_k=cfg.top_k)
    if cfg.max_new_tokens < 1:
        raise UsageError(f"--max-new-tokens {cfg.max_new_tokens} must be at least 1")
    if cfg.batch_rows < 2:
        raise UsageError(f"--batch-rows {cfg.batch_rows} must be at least 2")
    if cfg.num_samples < 1:
        raise UsageError(f"--num-samples {cfg.num_samples} must be at least 1")
    if cfg.num_samples > 1 and cfg.greedy:
        raise UsageError(f"--num-samples {cfg.num_samples} with --greedy would repeat one text; "
                         "drop --greedy to sample")
    warn_unstable(lambdas)
    items = load_prompts(cfg)
    lm = load_model(cfg, generation=True)
    style = prompt_style(lm, cfg)
    jobs, meta = [], []
    for it in items:
        base = tuple(branch_ids(lm, style, it["prompt"], it["contrast"] or None))
        ctx = tuple(branch_ids(lm, style, it["prompt"], it["context"]))
        key = "\x1f".join((it["prompt"], it["context"], it["contrast"]))
        for k in range(cfg.num_samples):
            jobs.append(SteerJob(base=base, contexts=(ctx,), key=sample_key(key, k)))
            meta.append((it, k))
    records = []
    for job, (it, k) in zip(jobs, meta):
        for lam in lambdas:
            rec = {"id": it["id"], "prompt": it["prompt"], "context": it["context"],
                   "contrast": it["contrast"], "lambda": lam}
            if cfg.num_samples > 1:
                rec["sample"] = k
            if not sampling.greedy:
                rec["seed"] = output_seed(cfg.seed, job.key, [lam])
            rec.update(text="", n_tokens=0, finish="", logprob=None, model=cfg.model,
                       dtype=lm.dtype)
            records.append(rec)
    n_l = len(lambdas)
    decoders: dict[int, IncrementalDecoder] = {}

    def on_step(chunk, tokens):
        if on_update is None:
            return
        for (j, li), toks in zip(chunk, tokens):
            i = j * n_l + li
            dec = decoders.setdefault(i, IncrementalDecoder(lambda ids: decode(lm, ids)))
            if len(toks) > len(dec.tokens):  # finished outputs stop growing
                records[i]["text"] = dec.push(toks[len(dec.tokens):])
                records[i]["n_tokens"] = len(toks)
        on_update(records)

    out = generate_steered(lm.model, jobs, lambdas, sampling, cfg.max_new_tokens,
                           eos_ids=lm.eos_ids, pad_id=lm.pad_id, seed=cfg.seed,
                           max_rows=cfg.batch_rows, on_step=on_step)
    for j, per_lambda in enumerate(out):
        for li, g in enumerate(per_lambda):
            r = records[j * n_l + li]
            r.update(text=decode(lm, g.tokens), n_tokens=len(g.tokens), finish=g.finish,
                     logprob=round(g.logprob, 4))
    if records and all(not r["text"].strip() for r in records):
        hint = ("it has no chat template, so the prompts went in as plain text and an instruct "
                "model may end its answer at once: give a model with a chat template, or a "
                "base model with --no-chat" if not style.chat else
                "check the model's chat template and end-of-sequence tokens")
        warn(f"every generation of {cfg.model} is empty; {hint}")
    if on_update is not None:
        on_update(records)
    if cfg.out is not None:
        write_jsonl(cfg.out, records)
    if cfg.markdown is not None:
        from hrirobust.core.artifacts import atomic_file

        with atomic_file(cfg.markdown) as f:
            f.write(markdown_tables(records))
    return records


def _cell(text: str) -> str:
    return " ".join(text.replace("|", "\\|").split()) or " "


def markdown_tables(records: Sequence[dict]) -> str:
    """Per prompt, a table in the shape of thesis Tables 7.1/7.2: a row per lambda, a column
    per context."""
    out = []
    prompts = list(dict.fromkeys(r["prompt"] for r in records))
    for p in prompts:
        rows = [r for r in records if r["prompt"] == p]
        contexts = list(dict.fromkeys(r["context"] for r in rows))
        lambdas = list(dict.fromkeys(r["lambda"] for r in rows))
        out.append(f"**Prompt: {_cell(p)}**\n")
        out.append("| λ | " + " | ".join(f"C: {_cell(c)}" for c in contexts) + " |")
        out.append("|---|" + "---|" * len(contexts))
        for lam in lambdas:
            cells = []
            for c in contexts:
                hit = [r for r in rows if r["context"] == c and r["lambda"] == lam]
                # several samples (--num-samples) share a cell, one per line
                cells.append("<br>".join(_cell(h["text"]) for h in hit) if hit else " ")
            out.append(f"| {lam:g} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)
