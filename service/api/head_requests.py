"""``HEAD`` on every ``GET`` route: the GET's status and headers, no body.

FastAPI routes answer only the methods they name, so without this a ``HEAD``
of ``/v1/jobs/{id}/image.exr`` is a 405. `HeadAsGet` runs a ``HEAD`` request
as the ``GET`` of the same URL (the same auth, the same status, the same
``Content-Type``, ``Content-Length``, ``ETag`` and ``Cache-Control``) and
sends the response's start only: once the headers are out the handler is
stopped, so a ``HEAD`` of a large file reads none of it and a ``HEAD`` of an
event stream ends at once. A route that names ``HEAD`` itself (``HEAD
/v1/assets/{sha256}``) answers it as it always did.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable

from starlette.routing import Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send


async def send_start_only(
    app: ASGIApp, scope: Scope, receive: Receive, send: Send, start: Callable[[Message], Message | None]
) -> None:
    """Run ``app``; when it starts its response, ``start(message)`` says what to do: a message (a start)
    is sent with an empty body and the app is stopped there; None lets the response through whole.

    The app is cancelled once the headers are out: what it would stream next is not needed."""
    done = asyncio.Event()
    passing: list[bool] = []

    async def send_start(message: Message) -> None:
        if done.is_set():
            return
        if passing:
            await send(message)
            return
        if message["type"] == "http.response.start":
            replaced = start(message)
            if replaced is None:
                passing.append(True)
                await send(message)
                return
            await send(replaced)
            await send({"type": "http.response.body", "body": b"", "more_body": False})
            done.set()

    task = asyncio.ensure_future(app(scope, receive, send_start))
    stop = asyncio.ensure_future(done.wait())
    try:
        await asyncio.wait({task, stop}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        stop.cancel()
        if not task.done():
            task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task  # the app's own exception (before its headers) propagates as it would have


class HeadAsGet:
    """ASGI middleware: a HEAD request is the GET of its URL, answered without the body."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] != "HEAD" or self._head_route_matches(scope):
            await self.app(scope, receive, send)
            return
        scope["method"] = "GET"  # in place: the access log (outside) reads the route and the user from this scope
        await send_start_only(self.app, scope, receive, send, lambda message: message)

    @staticmethod
    def _head_route_matches(scope: Scope) -> bool:
        """Whether a route names HEAD itself (its own answer, not the GET's)."""
        app = scope.get("app")
        for route in getattr(getattr(app, "router", None), "routes", ()):
            if "HEAD" in (getattr(route, "methods", None) or ()) and "GET" not in route.methods:
                match, _ = route.matches(scope)
                if match == Match.FULL:
                    return True
        return False
