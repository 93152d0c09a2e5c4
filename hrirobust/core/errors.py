"""The one error type the CLI turns into a one-line message and exit code 2."""

from __future__ import annotations


class UsageError(Exception):
    """Bad input from the user: a wrong flag, a missing file, an artifact of the wrong kind.

    The message is printed as a single line on stderr; it should name the offending argument
    or file and say how to fix it.
    """

    exit_code = 2

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))
