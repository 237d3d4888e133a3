"""The Prometheus families of `service.protocol.farm_metrics`: read from Redis at scrape time.

Farm-wide (the same from every API instance, since Redis counts them)::

    clfarm_task_failures_total{kind}        failed task attempts (kind: tile, photon)
    clfarm_task_retries_total{kind}         failed tasks queued again
    clfarm_task_takeovers_total{kind}       tasks taken over from a worker that stopped renewing its lease
    clfarm_job_duration_seconds             histogram: submit to done, per finished job
    clfarm_assembly_seconds                 histogram: a job's final assembly (tiles to EXR)
    clfarm_scene_prepare_seconds            histogram: a job's scene made ready on a worker (parse, BVH, upload)

Per registered worker (label ``worker``)::

    clfarm_worker_tiles_total               tiles it completed
    clfarm_worker_samples_total             samples it rendered in them
    clfarm_worker_render_seconds_total      seconds it spent rendering them
    clfarm_worker_tiles_per_second          tiles / render seconds, since it started
    clfarm_worker_samples_per_second        samples / render seconds, since it started
"""

from __future__ import annotations

from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, HistogramMetricFamily

from ..protocol.queue import Queue

_COUNTER_HELP = {
    "failures": "Failed task attempts",
    "retries": "Failed tasks queued again for another attempt",
    "takeovers": "Tasks taken over from a worker that stopped renewing its lease",
}
_HISTOGRAMS = {
    "job_seconds": ("clfarm_job_duration_seconds", "Time from submit to done of a finished job"),
    "assembly_seconds": ("clfarm_assembly_seconds", "Time of a job's final assembly (tile results to the EXR)"),
    "scene_prepare_seconds": ("clfarm_scene_prepare_seconds", "Time a worker took to make a job's scene ready (parse, BVH, upload)"),
}


class FarmMetricsCollector:
    def __init__(self, queue: Queue):
        self.queue = queue

    def collect(self):
        fm = self.queue.farm_metrics()
        for counter, text in _COUNTER_HELP.items():
            family = CounterMetricFamily(f"clfarm_task_{counter}", text, labels=["kind"])
            for (c, kind), n in fm["counters"].items():
                if c == counter:
                    family.add_metric([kind], n)
            yield family
        for name, (metric, text) in _HISTOGRAMS.items():
            buckets, count, total = fm["histograms"][name]
            yield HistogramMetricFamily(metric, text, buckets=[(repr(b), n) for b, n in buckets] + [("+Inf", count)], sum_value=total)
        yield from self._workers()

    def _workers(self):
        rows = self.queue.worker_throughput()
        tiles = CounterMetricFamily("clfarm_worker_tiles", "Tiles the worker completed", labels=["worker"])
        samples = CounterMetricFamily("clfarm_worker_samples", "Samples the worker rendered", labels=["worker"])
        seconds = CounterMetricFamily("clfarm_worker_render_seconds", "Seconds the worker spent rendering tiles", labels=["worker"])
        tps = GaugeMetricFamily("clfarm_worker_tiles_per_second", "Tiles per second of render time, since it started", labels=["worker"])
        sps = GaugeMetricFamily(
            "clfarm_worker_samples_per_second", "Samples per second of render time, since it started", labels=["worker"]
        )
        for row in rows:
            w, busy = [row["worker"]], row["render_seconds"]
            tiles.add_metric(w, row["tiles_done"])
            samples.add_metric(w, row["samples_rendered"])
            seconds.add_metric(w, busy)
            tps.add_metric(w, row["tiles_done"] / busy if busy > 0 else 0.0)
            sps.add_metric(w, row["samples_rendered"] / busy if busy > 0 else 0.0)
        yield from (tiles, samples, seconds, tps, sps)
