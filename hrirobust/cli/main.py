"""Entry point: builds the typer app from the verb modules and owns the single error path.

A `UsageError` (bad input) becomes one line on stderr and exit code 2, as do click's own usage
errors; any other exception exits 1 with a one-line summary. `HRIROBUST_DEBUG=1` shows the
traceback.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import sys
import traceback
import warnings
from typing import Optional

import typer
from typer.core import TyperGroup

import hrirobust
from hrirobust.cli import _click as click
from hrirobust.cli._preflight import guard_all
from hrirobust.cli.output import install_progress
from hrirobust.core import progress
from hrirobust.core.errors import UsageError

HELP = (
    "hrirobust: build and stress-test human-AI systems. Preference-based reward learning, "
    "assisted reward design, simulated humans and PALM, RIGID, and context steering, as "
    "composable verbs that read and write file artifacts."
)


# The verb groups of `--help`, in the README's order; each verb names its own with typer's
# `rich_help_panel` (a test checks that every verb has one of these).
PANELS = (
    "RL engine", "Preference learning", "Assisted reward design", "Simulated humans", "PALM",
    "RIGID", "Context steering", "Glue",
)


class PanelGroup(TyperGroup):
    """Plain-text help that still lists the verbs under their `rich_help_panel`.

    typer draws panels only through rich (`rich_markup_mode` set); the app keeps
    `rich_markup_mode=None` so help stays plain text (greppable, the same in man pages, no markup
    read out of `[...]` in help strings), and this class groups the command list instead.
    """

    def format_commands(self, ctx, formatter) -> None:
        commands = [(n, self.get_command(ctx, n)) for n in self.list_commands(ctx)]
        commands = [(n, c) for n, c in commands if c is not None and not c.hidden]
        if not commands:
            return
        width = max(len(n) for n, _ in commands)
        limit = formatter.width - 6 - width
        panels: dict[str, list[tuple[str, str]]] = {}
        for name, cmd in commands:
            panel = getattr(cmd, "rich_help_panel", None) or "Commands"
            panels.setdefault(panel, []).append((name.ljust(width), cmd.get_short_help_str(limit)))
        for panel in [p for p in PANELS if p in panels] + [p for p in panels if p not in PANELS]:
            with formatter.section(panel):
                formatter.write_dl(panels[panel])


def _version(value: bool) -> None:
    if value:
        typer.echo(f"hrirobust {hrirobust.__version__}")
        raise typer.Exit()


def build_app() -> typer.Typer:
    """The typer app with every verb group under `hrirobust.cli` registered."""
    app = typer.Typer(
        name="hrirobust", help=HELP, no_args_is_help=True, add_completion=False, cls=PanelGroup,
        pretty_exceptions_enable=False, rich_markup_mode=None,
        context_settings={"help_option_names": ["-h", "--help"]},
    )

    @app.callback()
    def _root(
        version: Optional[bool] = typer.Option(
            None, "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ) -> None:
        """hrirobust: build and stress-test human-AI systems."""

    modules = []
    pkg = importlib.import_module("hrirobust.cli")
    for info in pkgutil.iter_modules(pkg.__path__):
        if info.name in ("main", "options", "output", "manpages") or info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"hrirobust.cli.{info.name}")
        if hasattr(mod, "register"):
            modules.append(mod)
    for mod in sorted(modules, key=lambda m: (getattr(m, "ORDER", 100), m.__name__)):
        mod.register(app)
    return app


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Library warnings (deprecated config keys, ...) as one line on stderr, like errors."""
    sys.stderr.write(f"hrirobust: warning: {message}\n")


def _fail(message: str, code: int) -> int:
    sys.stderr.write(f"hrirobust: error: {message}\n")
    return code


def run(argv: list[str] | None = None) -> int:
    """Run the CLI on `argv` and return the exit code (for tests and `main`)."""
    debug = os.environ.get("HRIROBUST_DEBUG", "") not in ("", "0")
    argv = sys.argv[1:] if argv is None else argv
    fmt = argv[argv.index("--format") + 1] if "--format" in argv[:-1] else "human"
    install_progress(fmt)  # rich bars on a terminal, plain periodic lines on stderr otherwise
    shown = warnings.showwarning
    warnings.showwarning = _show_warning
    try:
        command = typer.main.get_command(build_app())
        guard_all(command)  # value and output checks, writer locks: before any verb's work
        rv = command.main(args=argv, prog_name="hrirobust", standalone_mode=False)
        return rv if isinstance(rv, int) else 0
    except UsageError as e:
        if debug:
            traceback.print_exc()
        return _fail(str(e), e.exit_code)
    except click.UsageError as e:
        if click.NoArgsIsHelpError is not None and isinstance(e, click.NoArgsIsHelpError):
            e.show()  # `hrirobust` or a group with no verb: help, not an error
            return 0
        if debug:
            traceback.print_exc()
        cmd = e.ctx.command_path if e.ctx is not None else "hrirobust"
        return _fail(f"{e.format_message()} (see '{cmd} --help')", 2)
    except click.Exit as e:
        return e.exit_code
    except click.Abort:
        return _fail("aborted", 1)
    except click.ClickException as e:
        return _fail(e.format_message(), e.exit_code)
    except KeyboardInterrupt:
        return _fail("interrupted", 130)
    except BrokenPipeError:
        return 0
    except Exception as e:  # an internal error: one line unless debugging
        if debug:
            traceback.print_exc()
        else:
            first = str(e).splitlines()[0] if str(e) else ""
            return _fail(
                f"internal error: {type(e).__name__}: {first} (HRIROBUST_DEBUG=1 shows the traceback)",
                1,
            )
        return 1
    finally:
        warnings.showwarning = shown
        progress.set_reporter(None)


def main() -> None:
    sys.exit(run(sys.argv[1:]))


if __name__ == "__main__":
    main()
