"""The farm-wide figures of ``/metrics`` that live in Redis, beside `stats`.

Whichever API instance is scraped answers the same numbers, because they are
counted in Redis where the event happens, never in one process's memory:

* Counters, in ``p:stats``, by task kind (``tile``, ``photon``), counted by the
  queue's scripts in the same step as the change: ``failures:<kind>`` (a task
  attempt that failed, `fail.lua`), ``retries:<kind>`` (a failed task queued
  again, `fail.lua`) and ``takeovers:<kind>`` (a task whose worker stopped
  renewing its lease, claimed by another, `claim.lua`).
* Histograms, in ``p:stats`` too, one per `HISTOGRAMS` name: ``h:<name>:le:<bound>``
  (cumulative counts), ``h:<name>:count`` and ``h:<name>:sum``, written by
  `observe` in one MULTI: ``job_seconds`` (submit to done, by the assembler),
  ``assembly_seconds`` (a job's final assembly, by the assembler) and
  ``scene_prepare_seconds`` (parse, BVH build and upload of a job's scene on a
  worker, by the worker).
* Per worker, in the worker's hash: ``tiles_done`` (the completion script),
  ``samples_rendered`` and ``render_seconds`` (the worker's own, sent with
  each heartbeat), from which `worker_throughput` gives tiles and samples per
  second of render time.
"""

from __future__ import annotations

from typing import Any, cast

from .connection import QueueClient

TASK_KINDS_COUNTED = ("tile", "photon")
COUNTERS = ("failures", "retries", "takeovers")

HISTOGRAMS: dict[str, tuple[float, ...]] = {
    "job_seconds": (1.0, 5.0, 15.0, 30.0, 60.0, 300.0, 900.0, 1800.0, 3600.0, 7200.0, 21600.0, 86400.0),
    "assembly_seconds": (0.01, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0),
    "scene_prepare_seconds": (0.01, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0),
}


class FarmMetrics(QueueClient):
    def observe(self, name: str, seconds: float) -> None:
        """Add one observation to histogram ``name`` (one of `HISTOGRAMS`), atomically."""
        bounds = HISTOGRAMS[name]
        value = max(0.0, float(seconds))
        st = self._k("stats")
        p = self.r.pipeline(transaction=True)
        for b in bounds:
            if value <= b:
                p.hincrby(st, f"h:{name}:le:{b!r}", 1)
        p.hincrby(st, f"h:{name}:count", 1)
        p.hincrbyfloat(st, f"h:{name}:sum", value)
        p.execute()

    def farm_metrics(self) -> dict[str, Any]:
        """{"counters": {(counter, kind): n}, "histograms": {name: (buckets [(bound, n)], count, sum)}}."""
        st = cast("dict[str, str]", self.r.hgetall(self._k("stats")))
        counters = {(c, kind): int(st.get(f"{c}:{kind}", 0)) for c in COUNTERS for kind in TASK_KINDS_COUNTED}
        histograms = {}
        for name, bounds in HISTOGRAMS.items():
            buckets = [(b, int(st.get(f"h:{name}:le:{b!r}", 0))) for b in bounds]
            histograms[name] = (buckets, int(st.get(f"h:{name}:count", 0)), float(st.get(f"h:{name}:sum", 0.0)))
        return {"counters": counters, "histograms": histograms}

    def worker_throughput(self) -> list[dict[str, Any]]:
        """Per registered worker: id, tiles_done, samples_rendered, render_seconds."""
        ids = cast("list[str]", self.r.zrange(self._k("workers"), 0, -1))
        p = self.r.pipeline(transaction=False)
        for wid in ids:
            p.hmget(self._k("worker", wid), ["tiles_done", "samples_rendered", "render_seconds"])
        out = []
        for wid, (tiles, samples, seconds) in zip(ids, p.execute(), strict=True):
            out.append(
                {
                    "worker": wid,
                    "tiles_done": int(tiles or 0),
                    "samples_rendered": int(samples or 0),
                    "render_seconds": float(seconds or 0.0),
                }
            )
        return out
