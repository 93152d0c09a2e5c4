"""Printing results: rich tables for people, one JSON object for programs; progress on stderr."""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Mapping, Sequence
from typing import Any

from hrirobust.core import progress
from hrirobust.core.errors import UsageError

FORMATS = ("human", "json")


def check_format(fmt: str) -> str:
    fmt = fmt.lower()
    if fmt not in FORMATS:
        raise UsageError(f"--format {fmt!r} is not one of human, json")
    return fmt


def console(stderr: bool = False):
    from rich.console import Console

    return Console(stderr=stderr, highlight=False, soft_wrap=True)


def emit(result: Mapping[str, Any], fmt: str = "human", title: str | None = None) -> None:
    """Print a flat result mapping: a two-column table (human) or one JSON line (json)."""
    if check_format(fmt) == "json":
        sys.stdout.write(json.dumps(result, default=str) + "\n")
        return
    from rich.table import Table

    table = Table(title=title, show_header=False, box=None, pad_edge=False)
    table.add_column(style="bold")
    table.add_column()
    for k, v in result.items():
        table.add_row(str(k), _fmt(v))
    console().print(table)


def emit_rows(rows: Sequence[Mapping[str, Any]], fmt: str = "human", title: str | None = None) -> None:
    """Print rows: rich tables (human) or one JSON list (json).

    Nothing is cut to an ellipsis where the terminal is narrow (an 80-column log, where
    stdout is no terminal, is 80 wide): a table too wide is split into several, each repeating
    the leading label columns (method, mode ...), and rows that fit no table are printed as
    `key  value` blocks."""
    if check_format(fmt) == "json":
        sys.stdout.write(json.dumps(list(rows), default=str) + "\n")
        return
    from rich.table import Table

    cols: list[str] = []
    for r in rows:
        cols.extend(k for k in r if k not in cols)
    out = console()
    cells = [[_fmt(r.get(c, "")) for c in cols] for r in rows]
    groups = _column_groups(cols, cells, out.width)
    if groups is None:
        _emit_records(out, cols, cells, title)
        return
    for g, idx in enumerate(groups):
        part = f" ({g + 1}/{len(groups)})" if len(groups) > 1 else ""
        table = Table(title=f"{title}{part}" if title else None)
        for i in idx:
            table.add_column(str(cols[i]))
        for row in cells:
            table.add_row(*[row[i] for i in idx])
        out.print(table)


def _column_groups(cols: Sequence[str], cells: Sequence[Sequence[str]], width: int) -> list[list[int]] | None:
    """Column indices of the tables that show every cell whole in `width` columns: the whole
    table if it fits, else the leading label columns (those with no numeric cell) repeated
    beside as many of the others as fit, table after table; None if even that cannot fit."""
    widths = [max([len(str(c))] + [len(row[i]) for row in cells]) + 3 for i, c in enumerate(cols)]
    if sum(widths) + 1 <= width:
        return [list(range(len(cols)))]
    key: list[int] = []
    for i in range(len(cols) - 1):
        if any(_numeric(row[i]) for row in cells):
            break
        key.append(i)
    base = sum(widths[i] for i in key) + 1
    groups: list[list[int]] = []
    for i in range(len(key), len(cols)):
        if base + widths[i] > width:
            return None
        if groups and base + sum(widths[j] for j in groups[-1][len(key):]) + widths[i] <= width:
            groups[-1].append(i)
        else:
            groups.append(key + [i])
    return groups


def _emit_records(out, cols: Sequence[str], cells: Sequence[Sequence[str]], title: str | None) -> None:
    """Rows whose cells cannot fit the terminal even split into tables: one block per row, a
    `key  value` line per column, nothing cut short."""
    from rich.text import Text

    if title:
        out.print(Text(title, style="italic"))
    pad = max(len(str(c)) for c in cols)
    for i, row in enumerate(cells):
        label = " / ".join(v for v in row if v and not _numeric(v))
        out.print(Text(f"[{i + 1}/{len(cells)}] {label}".rstrip(), style="bold"))
        for c, v in zip(cols, row):
            out.print(Text(f"  {str(c):<{pad}}  {v}"))


def _numeric(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


class RichReporter(progress.Reporter):
    """Progress bars on stderr (installed only when stderr is a terminal)."""

    def __init__(self):
        from rich.progress import (
            BarColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._progress = Progress(
            TextColumn("[bold]{task.description}"), BarColumn(),
            TextColumn("{task.completed:.0f}/{task.total:.0f}"), TimeElapsedColumn(),
            TimeRemainingColumn(), TextColumn("{task.fields[info]}"),
            console=console(stderr=True), transient=True,
        )
        self._open = 0

    def task(self, description: str, total: float | None = None) -> progress.Task:
        if self._open == 0:
            self._progress.start()
        self._open += 1
        tid = self._progress.add_task(description, total=total, info="")
        reporter = self

        class _T(progress.Task):
            def advance(self, n: float = 1, **fields: Any) -> None:
                info = " ".join(f"{k}={_fmt(v)}" for k, v in fields.items())
                reporter._progress.update(tid, advance=n, **({"info": info} if fields else {}))

            def close(self) -> None:
                reporter._progress.remove_task(tid)
                reporter._open -= 1
                if reporter._open == 0:
                    reporter._progress.stop()

        return _T()


def _duration(seconds: float) -> str:
    m, s = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s" if m else f"{s}s"


class LineReporter(progress.Reporter):
    """Plain progress lines on stderr, for logs (stderr not a terminal, or `--format json`).

    A task stays silent for its first `every` seconds, so short runs print nothing (and an error
    stays one line); after that it prints at most one line per `every` seconds as it advances,
    and a last line when it ends. `HRIROBUST_PROGRESS_EVERY` sets `every` (seconds, default 10).
    """

    def __init__(self, every: float | None = None, stream=None, clock=time.monotonic):
        if every is None:
            try:
                every = float(os.environ.get("HRIROBUST_PROGRESS_EVERY", "10"))
            except ValueError:
                every = 10.0
        self.every, self._stream, self._clock = every, stream, clock

    def _write(self, line: str) -> None:
        stream = self._stream or sys.stderr
        stream.write(f"hrirobust: {line}\n")
        stream.flush()

    def task(self, description: str, total: float | None = None) -> progress.Task:
        reporter, start = self, self._clock()

        class _T(progress.Task):
            done, last, spoke, info = 0.0, start, False, ""

            def _line(self, now: float, end: bool = False) -> str:
                count = f"{self.done:.0f}/{total:.0f} ({100 * self.done / total:.0f}%)" if total else f"{self.done:.0f}"
                line = f"{description}: {count}, {_duration(now - start)} elapsed"
                if total and not end and self.done:
                    line += f", about {_duration((now - start) * (total - self.done) / self.done)} left"
                return line + (", done" if end else "") + (f", {self.info}" if self.info else "")

            def advance(self, n: float = 1, **fields: Any) -> None:
                self.done += n
                if fields:
                    self.info = " ".join(f"{k}={_fmt(v)}" for k, v in fields.items())
                now = reporter._clock()
                if now - self.last >= reporter.every:
                    self.last, self.spoke = now, True
                    reporter._write(self._line(now))

            def close(self) -> None:
                now = reporter._clock()
                if self.spoke or now - start >= reporter.every:
                    reporter._write(self._line(now, end=True))

        return _T()


def install_progress(fmt: str = "human") -> None:
    """Progress bars when stderr is a terminal and output is for people; plain lines otherwise.

    stdout stays the result alone (one JSON document with `--format json`); progress only ever
    goes to stderr.
    """
    if fmt == "human" and sys.stderr.isatty():
        progress.set_reporter(RichReporter())
    else:
        progress.set_reporter(LineReporter())
