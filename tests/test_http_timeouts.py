"""Slow clients are dropped, over real sockets to the real `clfarm serve` (uvicorn).

With ``header_timeout_seconds`` and ``body_idle_timeout_seconds`` at 1 s, 20
slow clients at once (request headers sent a byte at a time, on a fresh or a
kept-alive connection; a body that stalls; a body that trickles with long
gaps; the rest of a body refused at once with 413, trickled) each get their
answer (408, or the 413) and a closed connection, while an ordinary request
is served beside them. What is asserted is that each one ends; the wait for it
is generous, so a loaded machine only makes the test slower. An upload that
keeps coming is not cut by either deadline, and a client that disconnects
mid-upload is one line in the API's log.
"""

from __future__ import annotations

import select
import socket
import time

import httpx
import pytest
from farm_fixtures import start_farm

GENEROUS = 90.0  # seconds for all 20 to be dropped (each is due about a second after it stalls)


@pytest.fixture(scope="module")
def slow_farm(tmp_path_factory):
    with start_farm(tmp_path_factory.mktemp("slow"), workers=0, header_timeout_seconds=1, body_idle_timeout_seconds=1) as farm:
        yield farm


class SlowClient:
    """A raw socket that sends `head` at once, then `drip` one byte every `every` seconds."""

    def __init__(self, farm, head: bytes, drip: bytes = b"", every: float = 0.2, first: bytes | None = None):
        self.sock = socket.create_connection(("127.0.0.1", farm.port), timeout=10)
        if first is not None:  # a complete request first: the slow one comes on a kept-alive connection
            self.sock.sendall(first)
            self._read_one_response()
        self.sock.sendall(head)
        self.sock.setblocking(False)
        self.drip, self.every, self.next = drip, every, time.monotonic() + every
        self.reply = b""
        self.closed = False

    def _read_one_response(self) -> None:
        data = b""
        while b"\r\n\r\n" not in data:
            data += self.sock.recv(4096)
        head, _, rest = data.partition(b"\r\n\r\n")
        length = int(next(line.split(b":")[1] for line in head.split(b"\r\n") if line.lower().startswith(b"content-length")))
        while len(rest) < length:
            rest += self.sock.recv(4096)
        assert head.startswith(b"HTTP/1.1 200"), head

    def tick(self, now: float) -> None:
        if self.closed or not self.drip or now < self.next:
            return
        try:
            self.sock.send(self.drip[:1])
        except OSError:  # the server closed it; the read side will see that
            return
        self.drip, self.next = self.drip[1:] or self.drip, now + self.every

    def on_readable(self) -> None:
        try:
            data = self.sock.recv(65536)
        except ConnectionResetError:
            data = b""
        except BlockingIOError:
            return
        self.reply += data
        if not data:
            self.closed = True
            self.sock.close()


def test_twenty_slow_clients_are_dropped_with_408(slow_farm):
    host = b"Host: farm\r\n"
    asset = b"POST /v1/assets HTTP/1.1\r\n" + host + b"Content-Type: application/octet-stream\r\nContent-Length: 5000\r\n\r\n"
    endless = b"X-Slow-" * 10_000  # never the end of the headers
    clients = []
    for _ in range(6):  # slowloris: the headers a byte at a time, on a new connection
        clients.append(SlowClient(slow_farm, b"GET /healthz HTTP/1.1\r\n" + host + b"X-Slow", drip=endless))
    for _ in range(4):  # the same on a connection that has just been served a request
        first = b"GET /healthz HTTP/1.1\r\n" + host + b"\r\n"
        clients.append(SlowClient(slow_farm, b"GET /healthz HTTP/1.1\r\n" + host + b"X-Slow", drip=endless, first=first))
    for i in range(4):  # a body that stops after 100 of its 5000 bytes
        clients.append(SlowClient(slow_farm, asset + bytes([i]) * 100))
    for i in range(4):  # a body that trickles, with gaps longer than the idle timeout
        clients.append(SlowClient(slow_farm, asset + bytes([i]) * 10, drip=bytes([i]) * 5000, every=4.0))
    too_large = asset.replace(b"Content-Length: 5000", b"Content-Length: 1000000000000")
    for i in range(2):  # a body refused at once (413) that the client goes on trickling
        clients.append(SlowClient(slow_farm, too_large + bytes([i]) * 10, drip=bytes([i]) * 5000))

    # An ordinary request is served while all 20 hold their connections.
    assert httpx.get(slow_farm.url + "/healthz", timeout=30).status_code == 200

    deadline = time.monotonic() + GENEROUS
    while not all(c.closed for c in clients) and time.monotonic() < deadline:
        now = time.monotonic()
        for c in clients:
            c.tick(now)
        readable, _, _ = select.select([c.sock for c in clients if not c.closed], [], [], 0.05)
        for c in clients:
            if not c.closed and c.sock in readable:
                c.on_readable()
    still_open = [i for i, c in enumerate(clients) if not c.closed]
    for c in clients:
        if not c.closed:
            c.sock.close()
    assert not still_open, f"slow clients {still_open} were still connected after {GENEROUS:.0f} s"
    for i, c in enumerate(clients):
        assert c.reply.startswith(b"HTTP/1.1 413 " if i >= 18 else b"HTTP/1.1 408 "), (i, c.reply[:200])
        assert i >= 18 or b"connection: close" in c.reply.lower(), (i, c.reply[:300])
    headers_reply = clients[0].reply.partition(b"\r\n\r\n")[2]
    body_reply = clients[10].reply.partition(b"\r\n\r\n")[2]
    assert b"header_timeout_seconds" in headers_reply and b"body_idle_timeout_seconds" in body_reply
    # Nothing of the dropped uploads stays behind, and the API still serves.
    assert list((slow_farm.data / "tmp").glob("*upload*")) == []
    assert httpx.get(slow_farm.url + "/healthz", timeout=30).status_code == 200


def test_a_client_that_disconnects_mid_upload_is_one_log_line(slow_farm):
    log = slow_farm.logs / "api.log"
    before = log.read_bytes()
    sock = socket.create_connection(("127.0.0.1", slow_farm.port), timeout=10)
    sock.sendall(b"POST /v1/assets HTTP/1.1\r\nHost: farm\r\nContent-Length: 100000\r\n\r\n" + b"x" * 1000)
    # Wait until the API has the 1000 bytes (its temporary file exists), then hang up.
    deadline = time.monotonic() + 60
    while not list((slow_farm.data / "tmp").glob("*upload*")):
        assert time.monotonic() < deadline, "the upload never started"
        time.sleep(0.02)
    sock.close()
    deadline = time.monotonic() + 60
    while b"disconnected" not in log.read_bytes()[len(before) :]:
        assert time.monotonic() < deadline, "no log line for the disconnect:\n" + log.read_text()[len(before) :]
        time.sleep(0.05)
    new = log.read_text()[len(before) :]
    # Besides the request's access record (service.api.access_log), which says 499.
    lines = [line for line in new.splitlines() if line.strip() and "clfarm.api.access" not in line]
    assert "Traceback" not in new and len(lines) == 1, new
    assert "POST /v1/assets" in lines[0] and "disconnected after" in lines[0]
    assert list((slow_farm.data / "tmp").glob("*upload*")) == [], "the half upload is removed"


def test_an_upload_that_keeps_coming_is_not_cut(tmp_path):
    """A body that arrives in small pieces, for several header timeouts, within the idle timeout."""
    with start_farm(tmp_path, workers=0, header_timeout_seconds=1, body_idle_timeout_seconds=20) as farm:

        def pieces():
            for i in range(16):
                time.sleep(0.25)
                yield bytes([i + 1]) * 64

        r = httpx.post(farm.url + "/v1/assets", content=pieces(), headers={"content-type": "application/octet-stream"}, timeout=60)
        assert r.status_code == 201, r.text
        assert r.json()["size"] == 16 * 64
