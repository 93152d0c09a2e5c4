"""Progress reporting without a UI dependency.

Library code calls `task(description, total)` and `advance()`; by default nothing is shown.
The CLI installs a reporter (`set_reporter`): rich bars when stderr is a terminal and the output
is for people, plain rate-limited lines on stderr otherwise (logs, `--format json`).
"""

from __future__ import annotations

from typing import Any


class Task:
    """A unit of long work; the base class ignores everything."""

    def advance(self, n: float = 1, **fields: Any) -> None:
        """Record `n` more units done; `fields` are shown beside the bar (e.g. loss=0.3)."""

    def __enter__(self) -> Task:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Finish the task."""


class Reporter:
    """Makes tasks; the base class makes silent ones."""

    def task(self, description: str, total: float | None = None) -> Task:
        return Task()


_reporter: Reporter = Reporter()


def set_reporter(reporter: Reporter | None) -> None:
    """Install `reporter` for this process (None restores the silent one)."""
    global _reporter
    _reporter = reporter or Reporter()


def task(description: str, total: float | None = None) -> Task:
    """Start a task on the current reporter."""
    return _reporter.task(description, total)
