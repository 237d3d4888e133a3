"""Logs and metrics of a real farm (Redis, uvicorn, a failing and a healthy worker process):

* ``/metrics`` counts the failed attempts and retries a faulty worker causes, the job's
  duration, its assembly and the scenes' preparation, each worker's tiles and samples
  (per second of render time), and the request latency per route template;
* ``GET /v1/jobs/{id}/tiles/{n}/log`` returns what the worker logged on each failed attempt
  of that tile, and only that tile's records;
* with ``CLFARM_LOG_FORMAT=json`` every line every process writes is a JSON object; the API
  writes an access record per request (method, path, route, status, duration, user); the
  workers write no per-request lines of the HTTP client;
* a takeover (a worker that stops renewing its lease) is counted in Redis, whichever API
  instance is scraped.
"""

from __future__ import annotations

import json
import os
import time

import pytest
from farm_fixtures import REPO, TESTS, redis_server, start_farm, tiny_scene  # noqa: F401
from live_workers import heartbeating
from prometheus_client.parser import text_string_to_metric_families

from service.protocol.queue import Queue, connect

FAULTY_ENV = {"PYTHONPATH": f"{TESTS}{os.pathsep}{REPO}"}
TILES = 16
SPP = 4


def scrape(client) -> dict[tuple[str, frozenset], float]:
    """Every sample of /metrics: (name, labels) -> value."""
    text = client.http.get("/metrics").text
    return {(s.name, frozenset(s.labels.items())): s.value for f in text_string_to_metric_families(text) for s in f.samples}


def value(samples, name: str, **labels) -> float:
    return samples.get((name, frozenset(labels.items())), 0.0)


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    with start_farm(tmp_path_factory.mktemp("observed"), workers=0, lease=2.0, log_format="json") as f:
        f.add_worker(module="faulty_worker", FAULTY_TILES="all", CLFARM_WORKER_ID="faulty", **FAULTY_ENV)
        f.add_worker(CLFARM_WORKER_ID="healthy")
        f.wait_workers(2)
        yield f


@pytest.fixture(scope="module")
def finished(farm):
    """A 16-tile job that the faulty worker fails tiles of (until it is blocklisted) and the healthy one renders."""
    before = scrape(farm.client)
    jid = farm.client.submit(tiny_scene(width=64, height=64, tile=16, spp=SPP, seed=2))["id"]
    job = farm.wait_job(jid, timeout=120)
    assert job["state"] == "done", job
    return jid, job, before


def test_failures_and_retries_are_counted(farm, finished):
    _, job, before = finished
    after = scrape(farm.client)
    failed_attempts = sum(t["attempts"] for t in job["tiles"]) - TILES
    failures = value(after, "clfarm_task_failures_total", kind="tile") - value(before, "clfarm_task_failures_total", kind="tile")
    retries = value(after, "clfarm_task_retries_total", kind="tile") - value(before, "clfarm_task_retries_total", kind="tile")
    takeovers = value(after, "clfarm_task_takeovers_total", kind="tile") - value(before, "clfarm_task_takeovers_total", kind="tile")
    assert failures >= 1, "the faulty worker failed no tile: the test proved nothing"
    assert failures + takeovers == failed_attempts
    assert retries == failures, "every failed tile was queued again (the job is done)"


def test_job_assembly_and_scene_times_are_histograms(farm, finished):
    _, job, before = finished
    after = scrape(farm.client)
    for name in ("clfarm_job_duration_seconds", "clfarm_assembly_seconds"):
        assert value(after, f"{name}_count") - value(before, f"{name}_count") == 1, name
        assert value(after, f"{name}_bucket", le="+Inf") == value(after, f"{name}_count")
    duration = value(after, "clfarm_job_duration_seconds_sum") - value(before, "clfarm_job_duration_seconds_sum")
    assert 0 < duration <= job["done_at"] - job["created_at"] + 1.0
    # Both workers built the scene (the faulty one again after each failure: a failed renderer is dropped).
    assert value(after, "clfarm_scene_prepare_seconds_count") - value(before, "clfarm_scene_prepare_seconds_count") >= 2
    assert value(after, "clfarm_scene_prepare_seconds_sum") > 0


def test_each_workers_tiles_and_samples_per_second(farm, finished):
    _, job, _ = finished
    healthy_tiles = sum(1 for t in job["tiles"] if t["worker"] == "healthy")
    assert healthy_tiles == TILES
    deadline = time.monotonic() + 10
    while True:  # the worker's samples arrive with its next heartbeat (within a second)
        m = scrape(farm.client)
        if value(m, "clfarm_worker_samples_total", worker="healthy") >= TILES * 16 * 16 * SPP or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert value(m, "clfarm_worker_tiles_total", worker="healthy") == TILES
    assert value(m, "clfarm_worker_samples_total", worker="healthy") == TILES * 16 * 16 * SPP
    seconds = value(m, "clfarm_worker_render_seconds_total", worker="healthy")
    assert seconds > 0
    assert value(m, "clfarm_worker_tiles_per_second", worker="healthy") == pytest.approx(TILES / seconds)
    assert value(m, "clfarm_worker_samples_per_second", worker="healthy") == pytest.approx(TILES * 16 * 16 * SPP / seconds)
    assert value(m, "clfarm_worker_tiles_total", worker="faulty") == 0


def test_http_latency_is_per_route_template(farm, finished):
    jid, _, _ = finished
    farm.client.http.get(f"/v1/jobs/{jid}")
    m = scrape(farm.client)
    routes = {dict(labels).get("route") for name, labels in m if name == "clfarm_http_request_duration_seconds_count"}
    assert value(m, "clfarm_http_request_duration_seconds_count", method="GET", route="/v1/jobs/{job_id}", status="200") >= 1
    assert "/metrics" in routes and not any(jid in r for r in routes), routes
    farm.client.http.get("/no/such/path")
    m = scrape(farm.client)
    assert value(m, "clfarm_http_request_duration_seconds_count", method="GET", route="unmatched", status="404") >= 1


def test_a_failed_tiles_log_is_its_own(farm, finished):
    jid, job, _ = finished
    failed = [t["index"] for t in job["tiles"] if t["attempts"] > 1]
    clean = [t["index"] for t in job["tiles"] if t["attempts"] == 1]
    assert failed and clean
    for n in failed:
        r = farm.client.http.get(f"/v1/jobs/{jid}/tiles/{n}/log")
        assert r.status_code == 200, r.text
        body = r.json()
        assert (body["job"], body["tile"]) == (jid, n) and body["attempts"]
        for attempt in body["attempts"]:
            assert attempt["worker"] == "faulty" and f"injected fault in tile {n}" in attempt["error"]
            text = "\n".join(attempt["lines"])
            assert f"about to fail tile {n}" in text and f"RuntimeError: injected fault in tile {n}" in text
            others = [m for m in range(TILES) if m != n and f"about to fail tile {m}\n" in text + "\n"]
            assert not others, f"tile {n}'s log holds the records of tiles {others}"
    assert farm.client.http.get(f"/v1/jobs/{jid}/tiles/{clean[0]}/log").json()["attempts"] == []
    missing = farm.client.http.get(f"/v1/jobs/{jid}/tiles/{TILES}/log")
    assert missing.status_code == 404 and missing.json()["errors"][0].startswith("tile: ")


def test_every_process_logs_json_with_an_access_log_and_no_http_client_noise(farm, finished):
    jid, _, _ = finished
    farm.client.http.get(f"/v1/jobs/{jid}")
    time.sleep(0.2)
    records = {}
    for name in ("api", "worker0", "worker1"):
        lines = [line for line in (farm.logs / f"{name}.log").read_text().splitlines() if line.strip()]
        assert lines, name
        records[name] = [json.loads(line) for line in lines]  # every line is one JSON object
        assert all({"ts", "level", "logger", "message"} <= set(r) for r in records[name])
    access = [r for r in records["api"] if r["logger"] == "clfarm.api.access"]
    mine = [r for r in access if r["path"] == f"/v1/jobs/{jid}" and r["method"] == "GET"]
    assert mine, access[-5:]
    assert mine[-1]["route"] == "/v1/jobs/{job_id}" and mine[-1]["status"] == 200 and mine[-1]["user"] == "default"
    assert isinstance(mine[-1]["duration_ms"], float) and mine[-1]["duration_ms"] > 0
    for name in ("worker0", "worker1"):
        loggers = {r["logger"] for r in records[name]}
        assert "clfarm.worker" in loggers
        assert not any(lg.split(".")[0] in ("httpx", "httpcore", "urllib3") for lg in loggers), loggers


def test_a_takeover_is_counted_in_redis(redis_server):  # noqa: F811
    from prometheus_client import generate_latest

    from service.api.routes.metrics import registry_for

    q = Queue(connect(redis_server.url), lease_seconds=0.3)
    q.submit("take00", priority=50, tiles=1, fields={"name": "t", "width": 16, "height": 16, "spp": 1, "tile_size": 16})
    first, _ = q.claim("w-old")
    with heartbeating(q, "w-new"):
        time.sleep(0.4)  # w-old stops renewing: its lease (0.3 s) lapses
        second, _ = q.claim("w-new")
    assert second is not None and second.tile == first.tile
    assert q.fail("w-new", second, "boom", []) == "requeued"
    # Two API instances would read these from the same Redis: a fresh Queue (another process's) sees them.
    text = generate_latest(registry_for(Queue(connect(redis_server.url)))).decode()
    assert 'clfarm_task_takeovers_total{kind="tile"} 1.0' in text
    assert 'clfarm_task_failures_total{kind="tile"} 1.0' in text
    assert 'clfarm_task_retries_total{kind="tile"} 1.0' in text
    q.r.close()


def test_clfarm_logs_prints_a_failed_tiles_log(farm, finished):
    import subprocess
    import sys

    from service.localfarm import python_env

    jid, job, _ = finished
    n = next(t["index"] for t in job["tiles"] if t["attempts"] > 1)
    env = python_env({"CLFARM_URL": farm.url})
    run = subprocess.run([sys.executable, "-m", "service.cli", "logs", jid, "--tile", str(n)], env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert "== attempt 1 on faulty: RuntimeError: injected fault in tile" in run.stdout
    assert f"about to fail tile {n}" in run.stdout
