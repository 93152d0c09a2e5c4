"""`ird-serve`: the assisted-reward-design loop with the designer at a web page (thesis §4.4).

The thesis ran assisted reward design with robotics experts through a web interface. This is
that interface for the loop of `hrirobust.ird.loop`: `design_loop` runs unchanged in a
background thread with a `WebDesigner`, a `Designer` whose `respond` waits for the page's
Accept, exactly as `TerminalDesigner` waits for a line at the terminal. The page plans the
proposed environment (and, in joint mode, every earlier one) for the designer's weights as the
sliders move, shows the posterior samples whose plans disagree most there, and accepts or undoes
answers.

The session (`hrirobust.ird.session.DesignSession`) holds the loop, the open question and the
history file; what the page sends is checked, and what it sees is built, in
`hrirobust.ird.page`.

`create_app(session)` is the Starlette app; the CLI (`hrirobust.cli.ird_serve`) binds it to a
socket and serves it with uvicorn.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from urllib.parse import urlsplit

from hrirobust.ird.page import PageError, world
from hrirobust.ird.session import DesignSession

STATIC = Path(__file__).parent / "static"
BODY_LIMIT = 64 << 10
"""The largest request body the page's API reads (64 KiB; an answer is well under 1 KiB): a
larger one is refused with 413 before it is parsed."""


def create_app(session: DesignSession, allowed_hosts: list[str] | None = None):
    """The Starlette app of the page and its JSON API around `session` (started and stopped with
    the app's lifespan). `allowed_hosts`: Host headers accepted (None: any), which keeps pages of
    other sites from reaching a loopback server through DNS rebinding."""
    from starlette.applications import Starlette
    from starlette.concurrency import run_in_threadpool
    from starlette.middleware import Middleware
    from starlette.middleware.trustedhost import TrustedHostMiddleware
    from starlette.responses import FileResponse, JSONResponse, Response
    from starlette.routing import Mount, Route
    from starlette.staticfiles import StaticFiles

    def refuse(status: int, message: str) -> JSONResponse:
        return JSONResponse({"error": message}, status_code=status)

    async def body(request) -> dict:
        """The request's JSON object; errors never echo the request back."""
        if request.headers.get("content-type", "").split(";")[0].strip().lower() != "application/json":
            raise PageError(415, "send the request as application/json")
        declared = request.headers.get("content-length", "")
        if declared.isdigit() and int(declared) > BODY_LIMIT:
            raise PageError(413, f"the request body is over {BODY_LIMIT // 1024} KiB")
        raw = b""
        async for chunk in request.stream():
            raw += chunk
            if len(raw) > BODY_LIMIT:
                raise PageError(413, f"the request body is over {BODY_LIMIT // 1024} KiB")
        try:
            data = json.loads(raw)
        except (ValueError, RecursionError):  # RecursionError: nested deeper than any answer
            raise PageError(400, "the request body is not valid JSON") from None
        if not isinstance(data, dict):
            raise PageError(400, "the request body must be a JSON object")
        return data

    def same_site(request) -> None:
        """Writes come from this page only: a browser names the page that sent a request in
        `Origin` and `Sec-Fetch-Site`, so a cross-site page's POST is refused (403) even when
        it manages the JSON content type."""
        if request.headers.get("sec-fetch-site", "").lower() == "cross-site":
            raise PageError(403, "a write from another site is refused")
        origin = request.headers.get("origin")
        if origin is not None and urlsplit(origin).netloc.lower() != request.headers.get("host", "").lower():
            raise PageError(403, "a write from another origin is refused")

    def endpoint(fn, *, post: bool, write: bool = False):
        async def handle(request):
            try:
                if write:
                    same_site(request)
                data = await body(request) if post else dict(request.query_params)
                return JSONResponse(await run_in_threadpool(fn, data))
            except PageError as e:
                return refuse(e.status, e.message)
        return handle

    def round_of(data):
        r = data.get("round")
        if isinstance(r, str) and r.lstrip("-").isdigit():
            return int(r)
        return r

    async def index(request):
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    @contextlib.asynccontextmanager
    async def lifespan(app):
        session.start()
        yield
        await run_in_threadpool(session.stop)

    routes = [
        Route("/", index),
        Route("/favicon.ico", lambda request: Response(status_code=204)),
        Route("/api/world", endpoint(lambda d: world(), post=False)),
        Route("/api/state", endpoint(lambda d: session.snapshot(), post=False)),
        Route("/api/why", endpoint(lambda d: session.why(round_of(d), d.get("token")), post=False)),
        Route("/api/plan", endpoint(lambda d: session.plan(d.get("round"), d.get("weights"), d.get("token")),
                                    post=True), methods=["POST"]),
        Route("/api/accept", endpoint(lambda d: session.accept(d.get("round"), d.get("weights"), d.get("token")),
                                      post=True, write=True), methods=["POST"]),
        Route("/api/undo", endpoint(lambda d: session.undo(d.get("round"), d.get("token")), post=True, write=True),
              methods=["POST"]),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]
    middleware = [Middleware(TrustedHostMiddleware, allowed_hosts=allowed_hosts)] if allowed_hosts else []
    app = Starlette(routes=routes, middleware=middleware, lifespan=lifespan)
    app.state.session = session
    return app
