"""How the API receives request bodies: an idle deadline, and a client gone mid-body.

`BodyIdleTimeout` is an ASGI middleware around every HTTP request. While the
body is still coming, each wait for its next chunk is bounded by
``body_idle_timeout_seconds`` (30 s by default): a client that stalls
mid-body (or trickles it slower than that) gets ``408`` with
``Connection: close`` and is dropped, and whatever the route was writing
(an asset's temporary file) is cleaned up as for any error. Once the body is
complete, waits are not bounded: a streaming response (the event stream)
listens for the client's disconnect for as long as it runs.

A client that disconnects before its body is complete (an interrupted
upload) is one warning line in the log, not the traceback of an exception
in the application. The deadline for the request line and headers, before
any of this runs, is the server's (`service.api.server`).
"""

from __future__ import annotations

import asyncio
import logging

from starlette.requests import ClientDisconnect
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .problem_details import PROBLEM_JSON, problem_bytes

log = logging.getLogger("clfarm.api.request_body")


class BodyTimeout(Exception):
    """No chunk of the request body arrived for the idle timeout."""


class BodyIdleTimeout:
    def __init__(self, app: ASGIApp, seconds: float):
        self.app = app
        self.seconds = seconds

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        body_done = False
        received = 0
        started = False

        async def timed_receive() -> Message:
            nonlocal body_done, received
            if body_done:
                return await receive()
            try:
                message = await asyncio.wait_for(receive(), self.seconds)
            except TimeoutError:
                raise BodyTimeout from None
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                body_done = not message.get("more_body", False)
            else:
                body_done = True  # http.disconnect
            return message

        async def tracked_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        what = f"{scope['method']} {repr(scope['path'])[1:-1]}"  # escaped: a path may hold a newline (%0a)
        try:
            await self.app(scope, timed_receive, tracked_send)
        except BodyTimeout:
            log.warning(
                "%s from %s: no body data for %g s after %d bytes (body_idle_timeout_seconds): 408, dropped",
                what,
                _client(scope),
                self.seconds,
                received,
            )
            if not started:
                await _send_timeout(send, self.seconds)
        except ClientDisconnect:
            log.warning("%s from %s: the client disconnected after %d bytes of the body", what, _client(scope), received)


def _client(scope: Scope) -> str:
    client = scope.get("client")
    return f"{client[0]}:{client[1]}" if client else "a client"


async def _send_timeout(send: Send, seconds: float) -> None:
    detail = f"body: no data for {seconds:g} s (body_idle_timeout_seconds); the request is dropped"
    body = problem_bytes(408, detail)
    headers = [(b"content-type", PROBLEM_JSON.encode()), (b"content-length", str(len(body)).encode()), (b"connection", b"close")]
    await send({"type": "http.response.start", "status": 408, "headers": headers})
    await send({"type": "http.response.body", "body": body, "more_body": False})
