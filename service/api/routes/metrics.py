"""Prometheus metrics, read from Redis at scrape time so every API instance reports the same farm.

The farm's figures (jobs, tiles, queue, workers; failures, retries, takeovers,
job/assembly/scene-prepare times, per-worker rates: `service.api.farm_metric_families`)
come from Redis; the request latency histogram is this instance's own
(`service.api.http_metrics`). docs/operations.md lists every metric.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response
from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, HistogramMetricFamily

from ...protocol.queue import Queue
from ..deps import Farm, error_responses, get_farm, require_client
from ..farm_metric_families import FarmMetricsCollector

router = APIRouter(tags=["metrics"], dependencies=[Depends(require_client)])


class FarmCollector:
    def __init__(self, queue: Queue):
        self.queue = queue

    def collect(self):
        st = self.queue.stats()
        jobs = GaugeMetricFamily("clfarm_jobs", "Jobs by state", labels=["state"])
        for state, n in st["jobs"].items():
            jobs.add_metric([state], n)
        yield jobs
        yield CounterMetricFamily("clfarm_tiles_rendered", "Tiles rendered and stored", value=st["tiles_rendered"])
        buckets = [(repr(b), n) for b, n in st["tile_seconds_buckets"]] + [("+Inf", st["tiles_rendered"])]
        yield HistogramMetricFamily(
            "clfarm_tile_seconds", "Render time of a tile on its worker", buckets=buckets, sum_value=st["tile_seconds_sum"]
        )
        yield GaugeMetricFamily("clfarm_queue_depth", "Tasks waiting to be claimed", value=st["queue_depth"])
        yield GaugeMetricFamily("clfarm_workers_alive", "Workers that heartbeat within the lease", value=st["workers_alive"])


def registry_for(queue: Queue) -> CollectorRegistry:
    registry = CollectorRegistry(auto_describe=False)
    registry.register(FarmCollector(queue))
    registry.register(FarmMetricsCollector(queue))
    return registry


@router.get("/metrics", response_class=Response, responses={200: {"content": {"text/plain": {}}}, **error_responses(401)})
def metrics(request: Request, farm: Farm = Depends(get_farm)) -> Response:
    own = getattr(request.app.state, "http_metrics", None)
    text = generate_latest(registry_for(farm.queue)) + (generate_latest(own.registry) if own is not None else b"")
    return Response(text, media_type=CONTENT_TYPE_LATEST)
