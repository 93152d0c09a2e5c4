"""User inputs of the cos verbs: lambda lists and grids, candidate contexts, JSONL files.

Every problem is a UsageError that names the flag (and the file line) and says what to do.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hrirobust.core.errors import UsageError, warn

MAX_GRID = 100_000
STABLE_LAMBDA = 4.0
"""|lambda| beyond which CoS generations tend to become incoherent (thesis sec. 7.10: "a general
rule of thumb is to choose -4 <= lambda <= 4")."""



def check_finite(value: float, flag: str) -> float:
    """`value` if it is a finite number, else a UsageError naming `flag`."""
    if not math.isfinite(float(value)):
        raise UsageError(f"{flag} {value}: give a finite number, e.g. {flag} -0.5")
    return float(value)


def warn_unstable(lambdas: Sequence[float], flag: str = "--lambda") -> None:
    """Warn (once) when a lambda lies outside the numerically stable range |lambda| <= 4."""
    far = [v for v in lambdas if abs(v) > STABLE_LAMBDA]
    if far:
        worst = max(far, key=abs)
        warn(f"{flag} includes {worst:g}: beyond |lambda| <= {STABLE_LAMBDA:g}, the range where CoS "
             "stays numerically stable (thesis sec. 7.10), generations may become incoherent")


def parse_lambdas(spec: str | Sequence[float], flag: str = "--lambda") -> list[float]:
    """A comma list (`-1,0,1,3`) or an inclusive range `start:stop:step` (`-3:3:0.1`), or a mix
    of both (`-1,0:2:0.5`). Empty results are errors."""
    if not isinstance(spec, str):
        vals = [float(v) for v in spec]
        if not vals:
            raise UsageError(f"{flag} is empty; give values such as -1,0,1,3 or a range -3:3:0.1")
        for v in vals:
            check_finite(v, flag)
        if len(vals) > MAX_GRID:
            raise UsageError(f"{flag} has {len(vals)} values; at most {MAX_GRID}")
        return vals
    out: list[float] = []
    for part in (p.strip() for p in spec.split(",")):
        if not part:
            continue
        if ":" in part:
            out.extend(_parse_range(part, flag))
        else:
            try:
                out.append(float(part))
            except ValueError:
                raise UsageError(f"{flag} {spec!r}: {part!r} is not a number; use a comma list "
                                 "such as -1,0,1,3 or a range start:stop:step") from None
    if not out:
        raise UsageError(f"{flag} {spec!r} is empty; give values such as -1,0,1,3 or a range "
                         "-3:3:0.1")
    bad = [v for v in out if not math.isfinite(v)]
    if bad:
        raise UsageError(f"{flag} {spec!r}: {bad[0]} is not a finite number")
    if len(out) > MAX_GRID:
        raise UsageError(f"{flag} {spec!r} has {len(out)} values in all; at most {MAX_GRID}: use "
                         "fewer ranges or larger steps")
    return out


def _parse_range(part: str, flag: str) -> list[float]:
    pieces = part.split(":")
    if len(pieces) != 3:
        raise UsageError(f"{flag} {part!r}: a range is start:stop:step, e.g. -3:3:0.1")
    try:
        start, stop, step = (float(p) for p in pieces)
    except ValueError:
        raise UsageError(f"{flag} {part!r}: start, stop and step must be numbers, e.g. -3:3:0.1") from None
    if not all(math.isfinite(x) for x in (start, stop, step)):
        raise UsageError(f"{flag} {part!r}: start, stop and step must be finite numbers, e.g. -3:3:0.1")
    if not step > 0:
        raise UsageError(f"{flag} {part!r}: the step must be positive, e.g. -3:3:0.1")
    if stop < start:
        raise UsageError(f"{flag} {part!r} is empty: start must not exceed stop, e.g. -3:3:0.1")
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    if n > MAX_GRID:
        raise UsageError(f"{flag} {part!r} has {n} points; at most {MAX_GRID}: use a larger step")
    return [round(start + i * step, 10) for i in range(n)]


def parse_contexts(spec: str, flag: str = "--contexts") -> list[str]:
    """Candidate contexts: a file with one context per line, or `C1|C2|...` inline."""
    p = Path(spec)
    if "|" not in spec and p.is_file():
        items = [line.strip() for line in p.read_text(encoding="utf-8").splitlines()]
        items = [c for c in items if c and not c.startswith("#")]
        where = f"{flag} {p}"
    else:
        items = [c.strip() for c in spec.split("|") if c.strip()]
        where = f"{flag} {spec!r}"
    seen: set[str] = set()
    for c in items:
        if c in seen:
            # the posterior is keyed by context: a repeat would merge with its twin and split
            # the mass between identical candidates
            raise UsageError(f"{where} lists the context {c!r} twice; give each candidate once")
        seen.add(c)
    if len(items) < 2:
        raise UsageError(f"{where} gives {len(items)} context(s); give at least two, as a file "
                         "with one per line or inline as \"C1|C2\"")
    return items


def read_jsonl(path: str | Path, required: Sequence[str] = (), flag: str = "--input",
               defaults: Mapping[str, Any] | None = None, types: Mapping[str, type] | None = None,
               ) -> list[dict]:
    """Rows of a JSONL file; each must be an object with every `required` field, where a field
    missing from a line may come from `defaults` (a flag's value; None means not given).

    `types` checks field types (str fields also accept numbers, which become strings)."""
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"{flag} {p} does not exist")
    defaults = {k: v for k, v in (defaults or {}).items() if v not in (None, "")}
    rows = []
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise UsageError(f"{flag} {p} is not UTF-8 text (byte {e.start}); save it as UTF-8") from None
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as e:
            raise UsageError(f"{flag} {p} line {n}: not valid JSON ({e.msg})") from None
        except RecursionError:
            raise UsageError(f"{flag} {p} line {n}: JSON nested too deeply") from None
        if not isinstance(obj, dict):
            raise UsageError(f"{flag} {p} line {n}: expected a JSON object, got "
                             f"{type(obj).__name__}")
        for key in required:
            if key not in obj or obj[key] is None:
                if key in defaults:
                    obj[key] = defaults[key]
                    continue
                need = ", ".join(required)
                raise UsageError(f"{flag} {p} line {n}: missing field '{key}' (each line "
                                 f"needs {need})")
        for key, tp in (types or {}).items():
            if key in obj and obj[key] is not None:
                obj[key] = _check_type(obj[key], tp, f"{flag} {p} line {n}: field '{key}'")
        obj["_line"] = n
        rows.append(obj)
    if not rows:
        raise UsageError(f"{flag} {p} has no lines; give one JSON object per line")
    return rows


def _check_type(value: Any, tp: type, where: str) -> Any:
    if tp is str:
        if isinstance(value, bool) or not isinstance(value, (str, int, float)):
            raise UsageError(f"{where} must be a string, got {json.dumps(value)[:60]}")
        return str(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, str) and value.strip().lstrip("-").isdigit():
                return int(value)
            raise UsageError(f"{where} must be an integer, got {json.dumps(value)[:60]}")
        return value
    if not isinstance(value, tp):
        raise UsageError(f"{where} must be a {tp.__name__}, got {json.dumps(value)[:60]}")
    return value


def write_jsonl(path: str | Path, rows: Sequence[Mapping]) -> None:
    from hrirobust.core.artifacts import atomic_file

    with atomic_file(path) as f:
        for r in rows:
            f.write(json.dumps(r, ensure_ascii=False) + "\n")
