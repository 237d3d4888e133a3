"""A unix-socket proxy in front of a real redis-server that can cut chosen commands.

`RedisProxy(upstream, path)` forwards every connection made to ``path`` to the Redis on the
``upstream`` socket, byte for byte. ``cut(pattern, times)`` arms it: the next ``times`` client
writes that contain ``pattern`` (a script's sha1, a key) are not forwarded; the proxy closes that
connection instead, which the client reads as Redis dropping it (ConnectionError), the command
never run. With ``after=True`` the command is forwarded and run, and the connection is closed
instead of passing its reply on: Redis died after the write, before answering. ``on_cut`` (a
callable) runs at each cut, before the connection closes: to kill -9 the process that sent it. ``cuts``
counts them, so a test can check that the fault really happened. It stands in for a Redis
killed or restarted at exactly one moment of a job's life, without a race. ``hold(pattern, times,
hook)`` cuts nothing: the command is run, and ``hook()`` runs (in the proxy's thread, no lock held:
it may talk to Redis through the proxy itself) before its reply is passed on. The client has read
what Redis held at that moment, and acts on it only after whatever the hook did (a DELETE of the job
over HTTP, say): a race of two requests played in one order. With ``before=True`` the hook runs
before the command is passed on (to hold it until something else has happened). Several holds may
be armed at once; ``holds`` counts the hooks run. ``delay(seconds)`` makes Redis slow: every reply reaches its client
that long after Redis sent it (a delay line per connection: replies keep their order, and a pipeline's replies that
arrive together are delayed once, as over a slow link); ``delay(0)`` ends it.
"""

from __future__ import annotations

import contextlib
import queue
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path


class RedisProxy:
    def __init__(self, upstream: str | Path, path: str | Path):
        self.upstream = str(upstream)
        self.path = str(path)
        self.cuts = 0
        self._pattern = b""
        self._left = 0
        self._after = False
        self._on_cut: Callable[[], object] | None = None
        self.holds = 0
        self._holds: list[list] = []  # [pattern, times left, hook, before]
        self._delay = 0.0
        self._lock = threading.Lock()
        self._server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._server.bind(self.path)
        self._server.listen(64)
        threading.Thread(target=self._accept, daemon=True).start()

    def cut(self, pattern: bytes, times: int, after: bool = False, on_cut: Callable[[], object] | None = None) -> None:
        with self._lock:
            self._pattern, self._left, self._after, self._on_cut = pattern, times, after, on_cut

    def hold(self, pattern: bytes, times: int, hook: Callable[[], object], before: bool = False) -> None:
        with self._lock:
            self._holds.append([pattern, times, hook, before])

    def delay(self, seconds: float) -> None:
        with self._lock:
            self._delay = seconds

    def _hooks_of(self, chunk: bytes) -> list[tuple[Callable[[], object], bool]]:
        """The hooks the client's ``chunk`` meets: (hook, before)."""
        found = []
        with self._lock:
            for h in self._holds:
                if h[1] > 0 and h[0] in chunk:
                    h[1] -= 1
                    self.holds += 1
                    found.append((h[2], h[3]))
        return found

    def _should_cut(self, chunk: bytes) -> str:
        """ "" (forward it), "before" (drop it and the connection) or "after" (forward it, drop the reply)."""
        with self._lock:
            if self._left > 0 and self._pattern in chunk:
                self._left -= 1
                self.cuts += 1
                if self._on_cut is not None:
                    self._on_cut()
                return "after" if self._after else "before"
            return ""

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._server.accept()
            except OSError:
                return  # closed
            up = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                up.connect(self.upstream)
            except OSError:
                client.close()
                continue
            reply_cut = threading.Event()  # set: the next reply on this connection is not passed on
            hooks: list[Callable[[], object]] = []  # run before the next reply on this connection is passed on
            threading.Thread(target=self._pump, args=(client, up, reply_cut, True, hooks), daemon=True).start()
            threading.Thread(target=self._pump, args=(up, client, reply_cut, False, hooks), daemon=True).start()

    def _delayed(self, dst: socket.socket) -> queue.SimpleQueue:
        """A delay line to ``dst``: put (when due, chunk) on it; None closes ``dst``."""
        line: queue.SimpleQueue = queue.SimpleQueue()

        def send() -> None:
            while (item := line.get()) is not None:
                time.sleep(max(0.0, item[0] - time.monotonic()))
                try:
                    dst.sendall(item[1])
                except OSError:
                    break
            with contextlib.suppress(OSError):
                dst.shutdown(socket.SHUT_RDWR)
            dst.close()

        threading.Thread(target=send, daemon=True).start()
        return line

    def _pump(
        self, src: socket.socket, dst: socket.socket, reply_cut: threading.Event, from_client: bool, hooks: list[Callable[[], object]]
    ) -> None:
        line = None if from_client else self._delayed(dst)
        try:
            while chunk := src.recv(65536):
                if not from_client and reply_cut.is_set():
                    break
                if from_client:
                    for hook, before in self._hooks_of(chunk):
                        if before:
                            hook()
                        else:
                            hooks.append(hook)  # (before the command goes: its reply cannot come first)
                if not from_client:
                    while hooks:
                        hooks.pop(0)()
                how = self._should_cut(chunk) if from_client else ""
                if how == "before":
                    break
                if how == "after":
                    reply_cut.set()
                if line is not None:
                    line.put((time.monotonic() + self._delay, chunk))
                else:
                    dst.sendall(chunk)
        except OSError:
            pass
        if line is not None:
            line.put(None)  # (the line closes dst once what it holds is sent)
            src.close()
            return
        for s in (src, dst):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()

    def close(self) -> None:
        self._server.close()
