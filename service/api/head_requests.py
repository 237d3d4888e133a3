"""``HEAD`` on every ``GET`` route: the GET's status and headers, no body.

FastAPI routes answer only the methods they name, so without this a ``HEAD``
of ``/v1/jobs/{id}/image.exr`` is a 405. `HeadAsGet` runs a ``HEAD`` request
that the app refuses with 405 again, as the ``GET`` of the same URL (the same auth, the same status, the same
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

from starlette.types import ASGIApp, Message, Receive, Scope, Send


async def send_start_only(app: ASGIApp, scope: Scope, receive: Receive, send: Send, start: Callable[[Message], Message | None]) -> None:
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
    """ASGI middleware: a HEAD request that the app refuses (405) is the GET of its URL, without the body."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] != "HEAD":
            await self.app(scope, receive, send)
            return
        # HEAD first, as it is: a route that names HEAD (or a Starlette route, a static file) answers it.
        refused = False

        async def unless_refused(message: Message) -> None:
            nonlocal refused
            if message["type"] == "http.response.start" and message["status"] == 405:
                refused = True
            if not refused:
                await send(message)

        await self.app(scope, receive, unless_refused)
        if refused:  # no route takes HEAD there: the GET's answer, headers only
            scope["method"] = "GET"  # in place: the access log (outside) reads the route and the user from this scope
            await send_start_only(self.app, scope, receive, send, lambda message: message)
