"""The one error type the CLI turns into a one-line message and exit code 2, and `warn`, the one
way library code warns the user."""

from __future__ import annotations

import sys


class UsageError(Exception):
    """Bad input from the user: a wrong flag, a missing file, an artifact of the wrong kind.

    The message is printed as a single line on stderr; it should name the offending argument
    or file and say how to fix it.
    """

    exit_code = 2

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


_WARNED: set[str] = set()


def warn(message: str) -> None:
    """One warning line on stderr, at most once per process for the same message."""
    message = " ".join(str(message).split())
    if message in _WARNED:
        return
    _WARNED.add(message)
    sys.stderr.write(f"hrirobust: warning: {message}\n")
    sys.stderr.flush()
