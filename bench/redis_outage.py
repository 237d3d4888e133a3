"""What a Redis outage does to the queue's leases, measured on the private Redis.

``python -m bench.redis_outage [--down 2.0]`` prints, for an outage of DOWN
seconds of each kind (SHUTDOWN and restart, kill -9 and restart on the same AOF,
SIGSTOP and SIGCONT):

1. the idle time of a pending entry (XPENDING's time since delivery) just before
   and just after the outage: whether Redis resets it (it does not: delivery times
   are absolute, and the AOF records each delivery as ``XCLAIM ... TIME <ms>``, so
   after the outage every entry looks idle for the outage's length on top);
2. whether the queue saw the outage (`Queue.clock`: its outages counter, and the
   grace it granted, in ms), and whether a second worker's claim right after the
   outage took over the first worker's task (it must not).
"""

from __future__ import annotations

import argparse
import os
import signal
import tempfile
import time
from pathlib import Path

from service.protocol.queue import Queue, connect
from service.redis_server import PrivateRedis

FIELDS = {"name": "b", "scene_sha256": "x", "width": 16, "height": 16, "spp": 1, "tile_size": 16}
LEASE = 0.5


def _idle(q: Queue) -> int:
    return int(q.r.xpending_range("clfarm:tasks:050", "workers", "-", "+", 1)[0]["time_since_delivered"])


def _outage(server: PrivateRedis, how: str, down: float) -> None:
    if how == "sigstop":
        os.kill(server.proc.pid, signal.SIGSTOP)
        time.sleep(down)
        os.kill(server.proc.pid, signal.SIGCONT)
        return
    if how == "shutdown":
        server.stop()
    else:
        server.proc.kill()
        server.proc.wait()
        server.proc = None
    time.sleep(down)
    server.start()


def measure(how: str, down: float) -> None:
    server = PrivateRedis(Path(tempfile.mkdtemp(prefix="clfarm-bench-"))).start()
    try:
        q = Queue(connect(server.url), lease_seconds=LEASE)
        q.submit("bench0", priority=50, tiles=2, fields=FIELDS)
        for w in ("w1", "w2"):
            q.heartbeat(w, {"host": "bench"})
        task, _ = q.claim("w1")
        time.sleep(0.2)
        before = _idle(q)
        _outage(server, how, down)
        after = _idle(q)
        other, _ = q.claim("w2")
        clock = q.clock()
        took = other is not None and other.tile == task.tile
        print(
            f"{how:9s} down {down:.1f} s: idle {before} ms before, {after} ms after (+{after - before} ms); "
            f"outages seen {clock['outages']}, grace {max(0, clock['grace_until'] - clock['seen'])} ms; "
            f"the other worker's claim {'TOOK OVER' if took else 'did not take over'} the live worker's task"
        )
        q.r.close()
    finally:
        server.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--down", type=float, default=2.0, help="seconds Redis is away (default 2.0, four leases of 0.5 s)")
    args = ap.parse_args()
    for how in ("shutdown", "kill-9", "sigstop"):
        measure(how, args.down)


if __name__ == "__main__":
    main()
