"""The click that typer runs on. typer 0.29 vendors its own copy (`typer._click`) with its
exit/abort exceptions in `typer.exceptions`. Import click names from here, never from `click`."""

from __future__ import annotations

from typer import exceptions as _texc
from typer._click import core, exceptions  # typer's vendored click (pinned: typer 0.29.x)

Command = core.Command
Context = core.Context
ClickException = exceptions.ClickException
UsageError = exceptions.UsageError
NoArgsIsHelpError = exceptions.NoArgsIsHelpError
Exit = _texc.Exit
Abort = _texc.Abort
