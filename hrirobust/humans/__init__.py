"""Simulated humans: co-optimised populations (thesis §5.4) and partners loaded from artifacts."""

import re as _re

POPULATION_KIND = "human-population"
"""Artifact kind of a population (`human-cooptimize --out`); here so readers need not import torch."""

MEMBER_NAME_MAX = 100
"""Longest member name: `<name>-human.safetensors` must stay a valid file name everywhere."""
MEMBER_NAME_RULE = f"letters, digits, _ . - only, at most {MEMBER_NAME_MAX} characters"
"""The rule member names follow, where a spec writes them and wherever one is read."""
_MEMBER_NAME = _re.compile(r"[A-Za-z0-9_.\-]+")


def member_name_ok(name: object) -> bool:
    """Whether `name` is a valid population member name (`MEMBER_NAME_RULE`): a plain file-name
    part, never a path (`.` and `..` alone are refused too)."""
    return (isinstance(name, str) and 0 < len(name) <= MEMBER_NAME_MAX and name not in (".", "..")
            and _MEMBER_NAME.fullmatch(name) is not None)


def short(value: object, limit: int = 40) -> str:
    """`repr(value)` cut to `limit` characters, for one-line errors."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 4] + "...'"
