"""The farm's figures for ``/metrics``: jobs per state, tiles rendered, tile times, workers, queue depth.

``p:stats`` is written by the completion script (one tile done: ``tiles_rendered``,
``tile_seconds_sum`` and the cumulative histogram ``le:<bound>`` over
`TILE_SECONDS_BUCKETS`); the rest is read from the job indexes, the worker
registry and the task streams (depth: entries not yet delivered).
"""

from __future__ import annotations

from typing import Any

import redis

from ..jobs import JobState
from .connection import QueueClient
from .keys import GROUP

TILE_SECONDS_BUCKETS = (0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 600.0)


class QueueStats(QueueClient):
    def stats(self) -> dict[str, Any]:
        now_ms = int(self.now() * 1000)
        p = self.r.pipeline(transaction=False)
        for s in JobState:
            p.zcard(self._k("jobs", s.value))
        p.hgetall(self._k("stats"))
        p.zcount(self._k("workers"), now_ms - self.lease_ms, "+inf")
        p.zrange(self._k("bands"), 0, -1)
        out = p.execute()
        n = len(JobState)
        jobs = {s.value: out[i] for i, s in enumerate(JobState)}
        st, alive, bands = out[n], out[n + 1], out[n + 2]
        depth = 0
        for b in bands:
            sk = self._k("tasks", f"{int(b):03d}")
            try:
                depth += max(0, self.r.xlen(sk) - int(self.r.xpending(sk, GROUP)["pending"]))
            except redis.ResponseError:
                pass
        buckets = [(b, int(st.get(f"le:{b!r}", st.get(f"le:{b}", 0)))) for b in TILE_SECONDS_BUCKETS]
        return {
            "jobs": jobs,
            "tiles_rendered": int(st.get("tiles_rendered", 0)),
            "tile_seconds_sum": float(st.get("tile_seconds_sum", 0.0)),
            "tile_seconds_buckets": buckets,
            "workers_alive": int(alive),
            "queue_depth": depth,
        }
