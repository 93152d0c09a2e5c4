"""Generate man pages (roff) from the typer app: `man/hrirobust.1` plus one page per verb.

    python -m hrirobust.cli.manpages man/

The output is deterministic (no dates), so a test can regenerate the pages and compare.
"""

from __future__ import annotations

import sys
from pathlib import Path

import hrirobust
from hrirobust.cli import _click as click


def _esc(text: str) -> str:
    lines = []
    for line in text.replace("\\", "\\\\").replace("-", "\\-").splitlines():
        if line.startswith((".", "'")):
            line = "\\&" + line
        lines.append(line)
    return "\n".join(lines)


def _walk(cmd, ctx, path: list[str]):
    """Yield (path, command, context) for every leaf command and group."""
    yield path, cmd, ctx
    if hasattr(cmd, "list_commands"):
        for name in cmd.list_commands(ctx):
            sub = cmd.get_command(ctx, name)
            if sub is None or getattr(sub, "hidden", False):
                continue
            sub_ctx = click.Context(sub, info_name=name, parent=ctx)
            yield from _walk(sub, sub_ctx, path + [name])


def _options_section(cmd, ctx) -> list[str]:
    out: list[str] = []
    for param in cmd.get_params(ctx):
        record = param.get_help_record(ctx)
        if record is None:
            continue
        names, help_text = record
        out += [".TP", f"\\fB{_esc(names)}\\fR", _esc(help_text or "")]
    return out


def _panel_rank(cmd) -> int:
    """Where a verb's `--help` panel comes (the order of `main.PANELS`); unpanelled verbs last."""
    from hrirobust.cli.main import PANELS

    panel = getattr(cmd, "rich_help_panel", None)
    return PANELS.index(panel) if panel in PANELS else len(PANELS)


def render_page(path: list[str], cmd, ctx) -> str:
    title = "-".join(path).upper()
    full = " ".join(path)
    short = cmd.get_short_help_str(limit=200) if hasattr(cmd, "get_short_help_str") else ""
    lines = [
        f'.TH {title} 1 "" "hrirobust {hrirobust.__version__}" "hrirobust manual"',
        ".SH NAME",
        f"{_esc(full)} \\- {_esc(short)}",
        ".SH SYNOPSIS",
        f"\\fB{_esc(full)}\\fR {_esc(' '.join(cmd.collect_usage_pieces(ctx)))}",
        ".SH DESCRIPTION",
    ]
    for para in (cmd.help or "").strip().split("\n\n"):
        lines += [_esc(" ".join(para.split())), ".PP"]
    lines.pop()
    opts = _options_section(cmd, ctx)
    if opts:
        lines += [".SH OPTIONS", *opts]
    if hasattr(cmd, "list_commands"):
        subs = [(n, cmd.get_command(ctx, n)) for n in cmd.list_commands(ctx)]
        subs = [(n, s) for n, s in subs if s is not None and not getattr(s, "hidden", False)]
        if subs:
            lines.append(".SH COMMANDS")
            panel = None
            for n, s in sorted(subs, key=lambda ns: _panel_rank(ns[1])):
                if isinstance(getattr(s, "rich_help_panel", None), str) and s.rich_help_panel != panel:
                    panel = s.rich_help_panel
                    lines.append(f".SS {_esc(panel)}")
                page = "-".join(path + [n])
                lines += [".TP", f"\\fB{_esc(n)}\\fR", f"{_esc(s.get_short_help_str(limit=200))} See \\fB{_esc(page)}\\fR(1)."]
    if len(path) == 1:
        lines += [
            ".SH EXIT STATUS",
            "0 on success, 2 on bad input (one line on stderr naming the problem), 1 on an "
            "internal error. HRIROBUST_DEBUG=1 prints tracebacks.",
        ]
    else:
        lines += [".SH SEE ALSO", "\\fBhrirobust\\fR(1)"]
    return "\n".join(lines) + "\n"


def generate(out_dir: str | Path) -> list[Path]:
    """Write every page to `out_dir` (stale pages removed); returns the paths written."""
    from hrirobust.cli.main import build_app
    from hrirobust.cli.main import typer as _typer

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    from hrirobust.cli._preflight import guard_all

    root = _typer.main.get_command(build_app())
    guard_all(root)  # the flags the preflight adds (--force) are on the pages too
    ctx = click.Context(root, info_name="hrirobust")
    written = []
    for path, cmd, cctx in _walk(root, ctx, ["hrirobust"]):
        p = out_dir / ("-".join(path) + ".1")
        p.write_text(render_page(path, cmd, cctx), encoding="utf-8")
        written.append(p)
    for old in out_dir.glob("*.1"):
        if old not in written:
            old.unlink()
    return written


if __name__ == "__main__":
    for p in generate(sys.argv[1] if len(sys.argv) > 1 else "man"):
        print(p)
