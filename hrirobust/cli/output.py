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
    """Print rows: a rich table (human) or one JSON list (json)."""
    if check_format(fmt) == "json":
        sys.stdout.write(json.dumps(list(rows), default=str) + "\n")
        return
    from rich.table import Table

    cols: list[str] = []
    for r in rows:
        cols.extend(k for k in r if k not in cols)
    table = Table(title=title)
    for c in cols:
        table.add_column(str(c))
    for r in rows:
        table.add_row(*[_fmt(r.get(c, "")) for c in cols])
    console().print(table)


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
