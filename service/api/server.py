"""How `clfarm serve` runs the API: uvicorn, with a deadline for each request's headers.

uvicorn closes an idle kept-alive connection (``timeout_keep_alive``) but has
no deadline for the request line and headers, so a client that sends them a
byte at a time (slowloris) holds a connection for as long as it likes, and
a few thousand such clients hold them all. `HeaderTimeoutProtocol` is
uvicorn's own h11 protocol with one timer: armed when a connection opens
and when the first byte of a next request arrives on a kept-alive one
(between requests, uvicorn's keep-alive timeout applies), cancelled when the
request's headers are complete. When it fires first, the client gets ``408
Request Timeout`` (if it had sent part of a request) and the connection is
closed: ``header_timeout_seconds``, 10 s by default. The same timer bounds
what a client sends after its request was answered early (the rest of a body
refused with 401 or 413). The body of a request being handled has its own
deadline, between any two of its chunks, in the app
(`service.api.request_body`). The protocol is always h11, whether or not
httptools is installed, so the guard holds everywhere.
"""

from __future__ import annotations

import asyncio
import logging

import uvicorn
from uvicorn.protocols.http.h11_impl import H11Protocol

from ..logging_setup import configure_logging
from ..settings import Settings
from .app import create_app
from .problem_details import problem_bytes

log = logging.getLogger("clfarm.api.server")

# The API's error body (problem details), written by hand: h11 sends a response only to a request it has parsed.
_TIMEOUT_DETAIL = "the request line and headers did not arrive within header_timeout_seconds"
_TIMEOUT_BODY = problem_bytes(408, _TIMEOUT_DETAIL)
_REQUEST_TIMEOUT = (
    b"HTTP/1.1 408 Request Timeout\r\ncontent-type: application/problem+json\r\nconnection: close\r\n"
    b"content-length: %d\r\n\r\n%s" % (len(_TIMEOUT_BODY), _TIMEOUT_BODY)
)


class HeaderTimeoutProtocol(H11Protocol):
    """uvicorn's h11 protocol, with ``header_timeout`` seconds for each request's line and headers."""

    header_timeout: float = 10.0
    _header_timer: asyncio.TimerHandle | None = None

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm_header_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm_header_timer()
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self._header_timer is None and not self._request_in_flight():
            self._arm_header_timer()  # the first byte of the next request on a kept-alive connection
        super().data_received(data)

    def handle_events(self) -> None:
        super().handle_events()
        if self._request_in_flight():
            self._disarm_header_timer()

    def handle_websocket_upgrade(self, event) -> None:
        self._disarm_header_timer()  # the transport is another protocol's from here on
        super().handle_websocket_upgrade(event)

    def _request_in_flight(self) -> bool:
        """A request's headers are in and its response is not done (the app has it)."""
        return self.cycle is not None and not self.cycle.response_complete

    def _arm_header_timer(self) -> None:
        self._disarm_header_timer()
        self._header_timer = self.loop.call_later(self.header_timeout, self._headers_too_slow)

    def _disarm_header_timer(self) -> None:
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None

    def _headers_too_slow(self) -> None:
        self._header_timer = None
        if self.transport.is_closing() or self._request_in_flight():
            return
        partial = bool(self.conn.trailing_data[0])  # bytes of a request line or headers, not yet a request
        if partial:
            client = f"{self.client[0]}:{self.client[1]}" if self.client else "a client"
            log.warning("%s sent no complete request headers in %g s (header_timeout_seconds): 408, closed", client, self.header_timeout)
            self.transport.write(_REQUEST_TIMEOUT)
        self.transport.close()


def header_timeout_protocol(seconds: float) -> type[HeaderTimeoutProtocol]:
    """The protocol class for uvicorn's ``http=``, with this header deadline."""
    return type("HeaderTimeoutProtocol", (HeaderTimeoutProtocol,), {"header_timeout": float(seconds)})


def serve(settings: Settings, fd: int | None = None) -> None:
    """Run the API on ``settings.host:settings.port`` until SIGINT or SIGTERM; with ``fd``, on that
    inherited socket, already bound and listening (the farm that started us claimed the port)."""
    import socket

    configure_logging(settings)
    config = uvicorn.Config(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level="warning",
        log_config=None,  # the process's logging is ours (service.logging_setup), JSON included
        access_log=False,  # the app writes its own access log, with the user and the route (service.api.access_log)
        timeout_graceful_shutdown=5,
        http=header_timeout_protocol(settings.header_timeout_seconds),
    )
    uvicorn.Server(config).run(sockets=[socket.socket(fileno=fd)] if fd is not None else None)
