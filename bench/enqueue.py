"""What a big job costs Redis: ``python -m bench.enqueue [TASKS] [CHUNK] [--done]``.

On a private redis-server (no AOF), a job of TASKS tiles (default 100 000) submitted
with an enqueue chunk of CHUNK (default settings.enqueue_chunk): the submit's time, each
further chunk's (median and max: each is one Redis script, which holds Redis alone), the
Redis memory per task queued (INFO memory), then a suspend, a resume and a priority change
(each with its chunks), a cancel and its clean-up chunks, a retry (its first chunk and
the rest) and a delete and its clean-up chunks, each timed. With ``--done`` the tiles are then claimed and completed
65 at a time (the claim and batch-completion scripts workers use) and the memory per done
task is printed too (what a finished job keeps until it is deleted).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

from service.protocol.enqueueing import DEFAULT_ENQUEUE_CHUNK
from service.protocol.queue import Queue, connect
from service.redis_server import PrivateRedis

FIELDS = {"name": "bench", "scene_sha256": "x", "width": 32, "height": 32, "spp": 1, "tile_size": 16}


def _timed(fn, *args):
    t = time.perf_counter()
    out = fn(*args)
    return out, (time.perf_counter() - t) * 1000


def _memory(q: Queue) -> int:
    return int(q.r.info("memory")["used_memory"])


def _clean_up(q: Queue) -> str:
    """The clean-up chunks after a cancel or delete (each one script): 'N chunks, median, max'."""
    chunks = []
    while True:
        (status, _), ms = _timed(q.clean_up_more, "big")
        chunks.append(ms)
        if status != "more":
            break
    return f"{len(chunks)} chunks (median {statistics.median(chunks):.0f} ms, max {max(chunks):.0f} ms)"


def main(tasks: int, chunk: int, done: bool) -> None:
    with tempfile.TemporaryDirectory() as d:
        server = PrivateRedis(Path(d) / "redis").start()
        try:
            q = Queue(connect(server.url), enqueue_chunk=chunk, lease_seconds=600)
            q.r.config_set("appendonly", "no")
            base = _memory(q)
            _, first = _timed(lambda: q.submit("big", priority=50, tiles=tasks, fields=FIELDS))
            chunks = []
            while True:
                (status, _, _), ms = _timed(q.enqueue_more, "big")
                chunks.append(ms)
                if status != "more":
                    break
            queued = (_memory(q) - base) / tasks
            median = statistics.median(chunks)
            print(
                f"{tasks} tasks, chunk {chunk}: submit {first:.0f} ms; {len(chunks)} more chunks, median {median:.0f} ms, "
                f"max {max(chunks):.0f} ms ({median * 1000 / chunk:.0f} µs a task); {queued:.0f} B a task queued"
            )
            if done:
                q.heartbeat("w1", {"host": "bench"})
                t = time.perf_counter()
                while tasks_ := q.claim_batch("w1", 64, "big")[0]:
                    q.complete_many("big", "w1", [(x.tile, x.fence, 0.0) for x in tasks_])
                print(f"claimed and completed in {time.perf_counter() - t:.1f} s: {(_memory(q) - base) / tasks:.0f} B a task done")
                return
            control = []
            for what, change in (("suspend", {"suspended": True}), ("resume", {"suspended": False}), ("priority", {"priority": 70})):
                _, ms = _timed(lambda change=change: q.control_job("big", **change))
                control.append(f"{what} {ms:.0f} ms + clean-up {_clean_up(q)}")
            print("; ".join(control))
            _, cancel = _timed(q.cancel, "big")
            cancel_rest = _clean_up(q)
            _, retry = _timed(q.retry, "big")
            _, rest = _timed(q.enqueue_all, "big")
            _, delete = _timed(q.delete, "big")
            delete_rest = _clean_up(q)
            print(
                f"cancel {cancel:.0f} ms + clean-up {cancel_rest}, retry {retry:.0f} ms + {rest:.0f} ms in chunks, "
                f"delete {delete:.0f} ms + clean-up {delete_rest}"
            )
        finally:
            server.stop()


if __name__ == "__main__":
    argv = [a for a in sys.argv[1:] if not a.startswith("--")]
    main(int(argv[0]) if argv else 100_000, int(argv[1]) if len(argv) > 1 else DEFAULT_ENQUEUE_CHUNK, "--done" in sys.argv)
