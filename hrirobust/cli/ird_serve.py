"""`hrirobust ird-serve`: assisted reward design at a local web page (thesis §4.4)."""

from __future__ import annotations

import errno
import ipaddress
import logging
import os
import re
import signal
import socket
import sys
import threading
from pathlib import Path
from typing import Annotated, Optional

import typer

from hrirobust.cli.ird import Candidates, Method, Particles
from hrirobust.cli.options import ConfigFile, Seed, Sets
from hrirobust.core.config import resolve_config
from hrirobust.core.errors import UsageError

ORDER = 31
LOOPBACK_NAMES = ("localhost",)


def _is_loopback(host: str) -> bool:
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def bind(host: str, port: int) -> socket.socket:
    """A listening socket on host:port, or a UsageError saying why it cannot be had."""
    if not 0 <= port <= 65535:
        raise UsageError(f"--port {port}: a port is a number from 1 to 65535 (0: any free port)")
    try:
        infos = socket.getaddrinfo(host.strip("[]"), port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except socket.gaierror as e:
        raise UsageError(f"--host {host!r} is not an address of this machine ({e.strerror}); "
                         "the default 127.0.0.1 serves this machine only") from None
    family, kind, proto, _, addr = infos[0]
    sock = socket.socket(family, kind, proto)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(addr)
        sock.listen(64)
    except OSError as e:
        sock.close()
        if e.errno == errno.EADDRINUSE:
            raise UsageError(f"--port {port} on {host} is in use by another program; choose another "
                             "--port (0 picks a free one)") from None
        raise UsageError(f"cannot listen on {host}:{port}: {e.strerror}; choose another --host or --port") from None
    return sock


def register(app: typer.Typer) -> None:
    @app.command("ird-serve", rich_help_panel="Assisted reward design", short_help="Run the design loop as a local web page.")
    def ird_serve(
        history: Annotated[Path, typer.Option("--history", help="Design history YAML (mode, designs: env + weights); every accepted answer is appended to it. A file that does not exist yet starts a new design (in --mode).")],
        out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Output artifact directory of the latest proposal (default: the history's name with .proposal); every round is kept in OUT.rounds/.")] = None,
        method: Method = None,
        mode: Annotated[Optional[str], typer.Option("--mode", help="joint or independent: the mode of a new design (a --history that does not exist yet; default joint). An existing history keeps its own.")] = None,
        port: Annotated[int, typer.Option("--port", help="TCP port (0: any free port).")] = 8000,
        host: Annotated[str, typer.Option("--host", help="Address to listen on; the default serves this machine only.")] = "127.0.0.1",
        particles: Particles = None,
        candidates: Candidates = None,
        seed: Seed = None,
        config: ConfigFile = None,
        sets: Sets = None,
    ) -> None:
        """Serve a web page that runs the design loop of `ird-propose --interactive` on the
        history file: it draws the proposed environment with the car's plan under your weights
        (sliders re-plan it at once), the posterior samples whose plans disagree most there and
        the earlier environments replanned (joint mode); Accept appends your weights to the
        history and proposes the next environment, Undo takes the last answer back. Runs until
        Ctrl-C. A --history that does not exist yet starts a new design there (saying so).

        Example: hrirobust ird-serve --history design.yaml --method infogain --port 8000
        """
        from hrirobust.cli._preflight import _check_output
        from hrirobust.core.locks import writer_lock
        from hrirobust.ird.acquisition import check_method
        from hrirobust.ird.history import History, load_history, write_history
        from hrirobust.ird.loop import DesignConfig

        method = check_method(method or "infogain")
        if mode is not None and mode not in ("joint", "independent"):
            raise UsageError(f"--mode {mode!r} is not one of joint, independent")
        cfg = resolve_config(DesignConfig, config, sets or [], particles=particles, candidates=candidates)
        where = history.resolve().parent
        new = not history.exists() and not history.is_symlink()
        if new:
            if not where.is_dir():
                raise UsageError(f"--history {history} does not exist, nor does its directory {where}: "
                                 "create the directory, or name a history file in an existing one")
            if not os.access(where, os.W_OK | os.X_OK):
                raise UsageError(f"--history {history} does not exist and cannot be created in {where} "
                                 "(not writable); name a history file somewhere writable")
        else:
            found = load_history(history)  # every entry checked now: the page never meets a bad file
            if mode is not None and mode != found.mode:
                raise UsageError(f"--mode {mode}: --history {history} is a {found.mode}-mode design; a history "
                                 "keeps its mode (--mode is for a new one)")
            if not (os.access(history, os.W_OK) and os.access(where, os.W_OK | os.X_OK)):
                raise UsageError(f"--history {history} is not writable (nor is it replaceable in {where}): "
                                 "ird-serve appends every accepted answer to it; copy it somewhere writable")
        if out is None:
            out = history.with_suffix(".proposal")
            _check_output("--out", out, True)
        if out.resolve() == history.resolve():
            raise UsageError(f"--out {out} is the --history file; give the proposal its own path")
        sock = bind(host, port)
        try:
            with writer_lock(history, "--history"), writer_lock(out, "--out"):
                if new and not history.exists():  # only now: nothing is created by a start that fails
                    write_history(history, History(mode or "joint", ()))
                    print(f"ird-serve: --history {history} did not exist: starting a new design there "
                          f"({mode or 'joint'} mode, no designs yet)", file=sys.stderr, flush=True)
                ended, rounds = _serve(sock, history, out, cfg, method, seed if seed is not None else 0, host)
        finally:
            sock.close()
        if not ended:
            _leave_now(rounds, out)


def _serve(sock: socket.socket, history: Path, out: Path, cfg, method: str, seed: int,
           host: str) -> tuple[bool, Path | None]:
    """Serve until SIGINT or SIGTERM; (whether the design loop's thread ended (see `_leave_now`),
    the session's rounds directory)."""
    # SIGTERM, like Ctrl-C, ends the serving below from the start (so the locks are released and
    # the exit is 0, as for any stop of a server that runs until one). uvicorn handles both while
    # it serves: it shuts down gracefully (its lifespan stops the session), then raises the
    # signal again with the handlers it found, which land here.
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _stopped) if main else None
    session = None
    try:
        import uvicorn

        from hrirobust.ird.serve import create_app
        from hrirobust.ird.session import DesignSession

        bound_host, bound_port = sock.getsockname()[:2]
        local = _is_loopback(host)
        allowed = ["localhost", "127.0.0.1", "[::1]", "::1", host] if local else None
        session = DesignSession(history, cfg, method, out, seed)
        url_host = "localhost" if host in LOOPBACK_NAMES else (f"[{bound_host}]" if ":" in bound_host else bound_host)
        print(f"ird-serve: http://{url_host}:{bound_port}/", flush=True)
        if local:
            print(f"  listening on {bound_host} only: this machine can open the page, others cannot "
                  "(--host 0.0.0.0 shares it on the network)", flush=True)
        else:
            print(f"  listening on {bound_host}: anyone who can reach this machine can open the page and "
                  "change the history", file=sys.stderr, flush=True)
        print(f"  accepted answers go to {history}; rounds are kept in {session.rounds_dir}; Ctrl-C stops",
              flush=True)
        server = uvicorn.Server(uvicorn.Config(create_app(session, allowed), log_level="warning",
                                               lifespan="on", access_log=False))
        server.run(sockets=[sock])
    except (KeyboardInterrupt, _Stopped):
        pass
    finally:
        # stop the session again in case the shutdown never got that far; it is bounded (see
        # DesignSession.stop), so a second signal meanwhile is ignored rather than cutting it
        quiet = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)} if main else {}
        try:
            ended = session.stop() if session is not None else True
        finally:
            if main:
                signal.signal(signal.SIGINT, quiet[signal.SIGINT])
                signal.signal(signal.SIGTERM, previous)
    print(f"ird-serve: stopped; {history} is as last accepted", flush=True)
    return ended, (session.rounds_dir if session is not None else None)


def _leave_now(rounds: Path | None = None, out: Path | None = None) -> None:
    """Exit 0 without the interpreter's finalisation, when the design loop's thread is still
    computing a proposal after the stop's few seconds (`DesignSession.stop`).

    Finalising with that thread alive would kill it as it next takes the GIL, which unwinds
    through torch's C++ frames and aborts the process (exit 134). The thread never writes the
    history, and its rounds are atomic artifacts (one cut short never looks whole), so the
    writer locks are released, the output flushed, and the process leaves at once. What the
    thread was writing and the process leaving now would orphan is removed first: a round in
    `rounds` (its `.tmp-roundNNN-*` folder) and the latest proposal at `out` (`.tmp-NAME-*`; a
    kill between its two renames puts the previous one back, `clean_stale`).
    """
    from hrirobust.core.atomic import clean_stale
    from hrirobust.core.locks import release_all

    if rounds is not None and Path(rounds).is_dir():
        for p in list(Path(rounds).iterdir()):
            m = re.match(r"^\.tmp-(round\d+)-", p.name)
            if m:  # the unfinished write of round m: ours, and its writer leaves with us
                clean_stale(Path(rounds) / m.group(1))
    if out is not None:  # the latest proposal, written after its round (`Rounds.save`)
        clean_stale(out)
    logging.shutdown()
    release_all()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


class _Stopped(Exception):
    """SIGTERM after uvicorn's graceful shutdown."""


def _stopped(signum, frame):
    raise _Stopped
