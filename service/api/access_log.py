"""The API's access log: one record per request, and its latency into ``/metrics``.

Logger ``clfarm.api.access``, level INFO, once the response is complete::

    GET /v1/jobs/ab12cd/image.exr 200 12.3 ms user=alice

With ``CLFARM_LOG_FORMAT=json`` the record's fields are the JSON object's:
``method``, ``path`` (without the query: no token or secret travels in one
anyway, but query strings are the user's), ``route`` (the template,
``/v1/jobs/{job_id}/image.exr``), ``status``, ``duration_ms``, ``user`` (the
authenticated user's name, ``anonymous`` on a farm without tokens, ``-``
when the request was refused before auth) and ``client`` (address:port).
``CLFARM_ACCESS_LOG=false`` turns the records off (the latency histogram
stays). A response that never completes (the client went away) is logged
with status 499 as nginx does.
"""

from __future__ import annotations

import logging
import time

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .http_metrics import HttpMetrics

log = logging.getLogger("clfarm.api.access")


def route_template(scope: Scope) -> str:
    """The template of the route that answered (``/v1/jobs/{job_id}``), ``unmatched`` if none did."""
    route = scope.get("route")
    path = getattr(route, "path", None)
    return path if isinstance(path, str) and path else "unmatched"


def user_name(scope: Scope) -> str:
    user = (scope.get("state") or {}).get("user")
    return getattr(user, "name", None) or "-"


class AccessLog:
    """ASGI middleware, outermost: logs each request and observes its latency."""

    def __init__(self, app: ASGIApp, metrics: HttpMetrics, enabled: bool = True):
        self.app = app
        self.metrics = metrics
        self.enabled = enabled

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        method, path = scope["method"], scope["path"]  # before HEAD is run as GET
        started = time.perf_counter()
        response: dict = {"status": 499, "stream": False}

        async def record(message: Message) -> None:
            if message["type"] == "http.response.start":
                response["status"] = message["status"]
                content_type = dict(message.get("headers", [])).get(b"content-type", b"")
                response["stream"] = content_type.startswith(b"text/event-stream")
            await send(message)

        try:
            await self.app(scope, receive, record)
        except Exception:
            response["status"] = 500
            raise
        finally:
            seconds = time.perf_counter() - started
            route = route_template(scope)
            if not response["stream"]:
                self.metrics.observe(method, route, response["status"], seconds)
            if self.enabled:
                self._log(scope, method, path, route, response["status"], seconds)

    @staticmethod
    def _log(scope: Scope, method: str, path: str, route: str, status: int, seconds: float) -> None:
        client = scope.get("client")
        fields = {
            "method": method,
            "path": path,
            "route": route,
            "status": status,
            "duration_ms": round(seconds * 1000, 3),
            "user": user_name(scope),
            "client": f"{client[0]}:{client[1]}" if client else "-",
        }
        log.info("%s %s %d %.1f ms user=%s", method, path, status, seconds * 1000, fields["user"], extra=fields)
