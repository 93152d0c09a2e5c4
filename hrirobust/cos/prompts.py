"""Prompts for CoS: how a (context, prompt) pair becomes the token ids of one branch.

The chat template (when the tokenizer has one and `--chat` allows it) wraps the user turn; the
context goes before or after the prompt (`--context-position`); a continuation to score is
tokenised as the model would write it after the prompt.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from hrirobust.core.errors import UsageError
from hrirobust.cos.models import LoadedLM, ModelOptions, first_line


@dataclasses.dataclass(frozen=True)
class PromptStyle:
    """How a (context, prompt) pair becomes the text of one branch."""

    chat: bool
    """Wrap the user turn in the tokenizer's chat template."""
    context_position: Literal["first", "last"] = "first"
    """Context before or after the prompt."""
    sep: str = " "
    """Text between context and prompt."""


def prompt_style(lm: LoadedLM, opts: ModelOptions, sep: str = " ") -> PromptStyle:
    chat = lm.has_chat_template if opts.chat is None else opts.chat
    if chat and not lm.has_chat_template:
        raise UsageError(f"--chat: model {lm.name} has no chat template; pass --no-chat for a "
                         "base model")
    if opts.context_position not in ("first", "last"):
        raise UsageError(f"--context-position {opts.context_position!r} is not first or last")
    if chat:
        _check_chat_template(lm)
    return PromptStyle(chat=chat, context_position=opts.context_position, sep=sep)


_PROBE = "hrirobust-probe-7f3a"


def _check_chat_template(lm: LoadedLM) -> None:
    """A chat template that drops the user's message (emptied or broken by hand) would make
    both branches the same header and every text empty or context-free: refuse it."""
    try:
        text = lm.tokenizer.apply_chat_template([{"role": "user", "content": _PROBE}],
                                                tokenize=False, add_generation_prompt=True)
    except Exception as e:  # jinja errors of a template edited by hand
        raise UsageError(f"--model {lm.name}: its chat template fails ({first_line(e)}); fix "
                         "it, or pass --no-chat to use plain text") from e
    if _PROBE not in str(text):
        raise UsageError(f"--model {lm.name}: its chat template leaves out the user's message; "
                         "fix the template, or pass --no-chat to use plain text")


def join_context(prompt: str, context: str | None, style: PromptStyle) -> str:
    if not context:
        return prompt
    if not prompt:
        return context
    parts = (context, prompt) if style.context_position == "first" else (prompt, context)
    return style.sep.join(parts)


def branch_ids(lm: LoadedLM, style: PromptStyle, prompt: str, context: str | None,
               response_prefix: str = "") -> list[int]:
    """Token ids of one branch: the user turn (context joined with the prompt) and, for chat
    models, the assistant header, then `response_prefix` (text the answer starts with)."""
    tok = lm.tokenizer
    user = join_context(prompt, context, style)
    if style.chat:
        text = tok.apply_chat_template([{"role": "user", "content": user}], tokenize=False,
                                       add_generation_prompt=True)
        ids = tok(text + response_prefix, add_special_tokens=False)["input_ids"]
    else:
        text = user + (style.sep + response_prefix if response_prefix and user else response_prefix)
        ids = tok(text, add_special_tokens=True)["input_ids"]
    if not ids:
        raise UsageError("the prompt is empty after formatting; give a --prompt or a --context")
    limit = context_limit(lm)
    if limit is not None and len(ids) >= limit:
        raise UsageError(f"the prompt with its context is {len(ids)} tokens, at or past the model's context of "
                         f"{limit} tokens; shorten the --prompt or --context")
    return list(ids)


def context_limit(lm: LoadedLM) -> int | None:
    """The model's context length in tokens (its config's `max_position_embeddings`), if it has one."""
    n = getattr(getattr(lm.model, "config", None), "max_position_embeddings", None)
    return int(n) if isinstance(n, int) and n > 0 else None


def text_ids(lm: LoadedLM, style: PromptStyle, text: str, after_prefix: bool = False) -> list[int]:
    """Token ids of a continuation to score. Without a chat template (and without a response
    prefix to continue) the text is preceded by the separator, as a base model would write it."""
    lead = "" if style.chat or after_prefix or text[:1].isspace() else style.sep
    ids = lm.tokenizer(lead + text, add_special_tokens=False)["input_ids"]
    if not ids:
        raise UsageError("a text to score is empty; give at least one token of text")
    return list(ids)


def decode(lm: LoadedLM, ids) -> str:
    return lm.tokenizer.decode(list(ids), skip_special_tokens=True)
