"""Workers that stay alive in queue-level tests: a thread heartbeating as a farm's workers do.

In a farm some worker heartbeats every lease/4 at most, so a silence of the whole
queue means Redis itself was away (see "Outages of the queue" in
`service.protocol.worker_registration`). A queue-level test that lets one worker's lease lapse
while another stays alive keeps that other one heartbeating with `heartbeating`.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

import redis

from service.protocol.queue import Queue


@contextlib.contextmanager
def heartbeating(q: Queue, *workers: str, every: float | None = None) -> Iterator[None]:
    """Heartbeat ``workers`` every ``every`` seconds (lease/10 by default) until the block ends."""
    period = every if every is not None else q.lease_ms / 10000.0
    stop = threading.Event()

    def beat() -> None:
        while not stop.is_set():
            for w in workers:
                try:
                    q.heartbeat(w, {"host": "test"})
                except (redis.RedisError, OSError):
                    pass  # Redis away on purpose (an outage test): beat again when it is back
            stop.wait(period)

    for w in workers:
        q.heartbeat(w, {"host": "test"})
    thread = threading.Thread(target=beat, name="heartbeats", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=30)
