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
from pathlib import Path

from hrirobust.ird.page import PageError, world
from hrirobust.ird.session import DesignSession

STATIC = Path(__file__).parent / "static"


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
        if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
            raise PageError(415, "send the request as application/json")
        try:
            data = await request.json()
        except ValueError:
            raise PageError(400, "the request body is not valid JSON") from None
        if not isinstance(data, dict):
            raise PageError(400, "the request body must be a JSON object")
        return data

    def endpoint(fn, *, post: bool):
        async def handle(request):
            try:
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
        Route("/api/why", endpoint(lambda d: session.why(round_of(d)), post=False)),
        Route("/api/plan", endpoint(lambda d: session.plan(d.get("round"), d.get("weights")), post=True),
              methods=["POST"]),
        Route("/api/accept", endpoint(lambda d: session.accept(d.get("round"), d.get("weights")), post=True),
              methods=["POST"]),
        Route("/api/undo", endpoint(lambda d: session.undo(d.get("round")), post=True), methods=["POST"]),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]
    middleware = [Middleware(TrustedHostMiddleware, allowed_hosts=allowed_hosts)] if allowed_hosts else []
    app = Starlette(routes=routes, middleware=middleware, lifespan=lifespan)
    app.state.session = session
    return app
