"""The API instance's own figures: request latency per route, for ``/metrics``.

``clfarm_http_request_duration_seconds{method, route, status}`` is a histogram
of how long this instance took to answer, from the request's arrival to its
last body byte. ``route`` is the route's template (``/v1/jobs/{job_id}``),
never the raw path, so a farm with a million jobs still has a few dozen
series; a path no route matches is ``unmatched``. Event streams (SSE) are not
in it: they last as long as the job. Unlike the farm's figures (read from
Redis, the same from every instance), these are per process: Prometheus
scrapes each API instance and sums them.
"""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Histogram

LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)


class HttpMetrics:
    """One per app (its own registry: two apps in one process, as in tests, do not share series)."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.latency = Histogram(
            "clfarm_http_request_duration_seconds",
            "Time this API instance took to answer a request, by route template",
            ["method", "route", "status"],
            buckets=LATENCY_BUCKETS,
            registry=self.registry,
        )

    def observe(self, method: str, route: str, status: int, seconds: float) -> None:
        self.latency.labels(method, route, str(status)).observe(seconds)
