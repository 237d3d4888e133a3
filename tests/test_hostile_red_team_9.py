"""Red-team round 9 (docs/security.md, "Red-team round 9"): entry points earlier rounds had not tried.

Each test is a probe that found something (fixed since) or that guards a promise the round checked: real
requests to a real API (redis-server, uvicorn; no workers) with tokens set, raw sockets where the bytes
themselves are the attack (an HTTP client would refuse to send them).
"""

from __future__ import annotations

import socket
from collections.abc import Iterator

import httpx
import pytest
from farm_fixtures import TestFarm, start_farm

TOKEN, WORKER = "round9-client-token", "round9-worker-token"


@pytest.fixture(scope="module")
def farm(tmp_path_factory) -> Iterator[TestFarm]:
    with start_farm(tmp_path_factory.mktemp("round9"), workers=0, token=TOKEN, worker_token=WORKER) as f:
        yield f


def raw_request(farm: TestFarm, head: bytes, timeout: float = 30.0) -> tuple[int, bytes]:
    """Send ``head`` (a request's line and headers, without the blank line) as bytes; the status and the body."""
    port = int(farm.url.rsplit(":", 1)[1])
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
        s.sendall(head + b"\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
        reply = b""
        while chunk := s.recv(65536):
            reply += chunk
    status_line, _, rest = reply.partition(b"\r\n")
    return int(status_line.split(b" ")[1]), rest.partition(b"\r\n\r\n")[2]


@pytest.mark.parametrize("expiry", [b"\xb2", b"\xb3\xb9", b"1\xb9"])
def test_a_session_cookie_whose_expiry_is_a_latin_1_superscript_is_a_401_not_a_500(farm, expiry):
    # A header is latin-1 text: "\xb2" is "²", which str.isdigit() takes for a digit and int() refuses.
    status, body = raw_request(farm, b"GET /v1/jobs HTTP/1.1\r\nCookie: clfarm_session=v2.default." + expiry + b".abc")
    assert status == 401, body
    assert b"bearer token" in body
    # The same cookie path still signs a browser in.
    with httpx.Client(base_url=farm.url, timeout=30) as c:
        assert c.post("/v1/session", headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
        assert c.get("/v1/jobs").status_code == 200
