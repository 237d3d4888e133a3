"""Retrying with backoff (service/backoff.py, on tenacity): the worker's API client against a real HTTP server.

The delays start at 0.1 s and double up to ``backoff_max``; every retry is logged at
warning with the reason and the delay; a 4xx is final at once (`ApiRefused`), and
``keep_trying()`` turning false ends the retries with `GaveUp` naming the last reason.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
import tenacity

from service.backoff import exponential
from worker.api_client import ApiClient, ApiRefused, GaveUp


class _Server:
    """Answers each GET with the next status of ``statuses`` (the last one from then on)."""

    def __init__(self, statuses: list[int]):
        self.statuses = statuses
        self.requests = 0
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                status = server.statuses[min(server.requests, len(server.statuses) - 1)]
                server.requests += 1
                body = b'{"detail": "down"}' if status >= 400 else b"{}"
                self.send_response(status)
                self.send_header("content-type", "application/json")
                self.send_header("content-length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args) -> None:
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()


@pytest.fixture
def serve(tmp_path) -> Iterator:
    servers: list[_Server] = []

    def start(statuses: list[int]) -> tuple[_Server, ApiClient]:
        s = _Server(statuses)
        servers.append(s)
        return s, ApiClient(s.url, None, tmp_path / "cache", backoff_max=0.3, timeout=30)

    yield start
    for s in servers:
        s.httpd.shutdown()
        s.httpd.server_close()


def test_delays_double_from_the_first_up_to_the_longest():
    wait = exponential(0.1, 0.3)
    delays = []
    state = tenacity.RetryCallState(None, None, (), {})
    for n in range(1, 6):
        state.attempt_number = n
        delays.append(wait(state))
    assert delays == pytest.approx([0.1, 0.2, 0.3, 0.3, 0.3])


def test_5xx_is_retried_with_a_warning_per_retry_until_the_api_answers(serve, caplog):
    server, api = serve([503, 503, 503, 200])
    with caplog.at_level(logging.WARNING, logger="clfarm.worker.api"):
        api.wait_ready(keep_trying=lambda: True)
    assert server.requests == 4
    assert [r.getMessage() for r in caplog.records] == [
        "API GET /readyz failed (HTTP 503: down); retrying in 0.1 s",
        "API GET /readyz failed (HTTP 503: down); retrying in 0.2 s",
        "API GET /readyz failed (HTTP 503: down); retrying in 0.3 s",
    ]


def test_keep_trying_false_gives_up_naming_the_last_reason(serve):
    server, api = serve([500])
    calls = []

    def keep_trying() -> bool:
        calls.append(1)
        return len(calls) < 3

    with pytest.raises(GaveUp, match=r"^HTTP 500: down$"):
        api.wait_ready(keep_trying)
    assert server.requests == 3  # asked after each failure: two retries, then no more


def test_a_4xx_is_refused_at_once(serve):
    server, api = serve([404])
    with pytest.raises(ApiRefused, match="HTTP 404: down") as e:
        api.wait_ready(keep_trying=lambda: True)
    assert e.value.status == 404 and server.requests == 1


def test_an_unreachable_api_is_retried_and_given_up_with_the_transport_error(tmp_path):
    api = ApiClient("http://127.0.0.1:9", None, tmp_path / "cache", backoff_max=0.3, timeout=5)  # discard port: refused
    tries = []
    with pytest.raises(GaveUp, match="ConnectError"):
        api.wait_ready(lambda: tries.append(1) or len(tries) < 2)
    assert len(tries) == 2
