"""``X-Content-Type-Options: nosniff`` on every response of the API.

Error bodies repeat the request's path (problem details' ``instance``) and assets are a user's bytes, served as
``application/octet-stream``: with ``nosniff`` no browser reads either as HTML or script whatever they hold (an
upload of ``<script>`` bytes, a path of ``/v1/jobs/<svg onload=...>``). The dashboard's own page and files add
their Content-Security-Policy (`service.api.routes.dashboard`).
"""

from __future__ import annotations

from starlette.datastructures import MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send


class NoSniff:
    """ASGI middleware: every HTTP response gets ``X-Content-Type-Options: nosniff`` (unless it set one)."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_header(message: Message) -> None:
            if message["type"] == "http.response.start":
                MutableHeaders(scope=message).setdefault("X-Content-Type-Options", "nosniff")
            await send(message)

        await self.app(scope, receive, send_with_header)
