"""An external Redis restarted without its data (no AOF, a FLUSHALL): the farm's processes keep
running. Workers drop the tiles of jobs that no longer exist (said once a job, no failure recorded
against a queue that is gone), the API's list, dashboard and job routes answer, ``clfarm status``
of a lost job exits non-zero saying it is not found, and new jobs render. Real redis-server, API,
worker process and CLI process."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import redis
from farm_fixtures import farm_factory, slow_spp, tiny_scene  # noqa: F401

REPO = Path(__file__).resolve().parents[1]


def _wait_for(path: Path, text: str, timeout: float = 60.0) -> str:
    deadline = time.monotonic() + timeout
    while text not in (found := path.read_text()):
        assert time.monotonic() < deadline, found[-3000:]
        time.sleep(0.05)
    return found


def test_redis_flushed_under_a_running_job(farm_factory, tmp_path):
    farm = farm_factory(workers=1, lease=1.0)
    farm.wait_workers(1)
    finished = farm.client.submit(tiny_scene(width=16, height=16, spp=2, seed=4))["id"]
    assert farm.wait_job(finished)["state"] == "done"
    kept = [p for p in farm.data.rglob("*.exr") if finished in str(p)]
    assert kept, "the finished job's image is not in the farm's folder"
    lost = farm.client.submit(tiny_scene(width=32, height=32, spp=slow_spp(0.5), seed=5))["id"]
    log_path = farm.logs / "worker0.log"
    farm.wait_rendering(lost)
    redis.Redis.from_url(farm.redis_url).flushall()  # what a restart without AOF leaves: nothing
    log = _wait_for(log_path, f"job {lost} no longer exists on the farm")
    assert log.count(f"job {lost} no longer exists") == 1, log
    with httpx.Client(base_url=farm.url, timeout=30) as http:
        assert http.get("/v1/jobs").json()["jobs"] == []
        assert http.get("/").status_code == 200 and http.get("/readyz").status_code == 200
        assert http.get(f"/v1/jobs/{lost}").status_code == 404
    env = {**os.environ, "CLFARM_URL": farm.url, "PYTHONPATH": str(REPO)}
    cli = subprocess.run([sys.executable, "-m", "service.cli", "status", lost], env=env, capture_output=True, text=True, timeout=60)
    assert cli.returncode != 0 and f"job {lost} not found" in cli.stdout + cli.stderr, (cli.stdout, cli.stderr)
    new = farm.client.submit(tiny_scene(width=16, height=16, spp=2, seed=6))["id"]
    assert farm.wait_job(new, timeout=60)["state"] == "done"
    log = log_path.read_text()
    assert "failed: ApiRefused" not in log and "could not record the failure" not in log, log[-3000:]
    assert farm.workers[0].poll() is None and farm.api.poll() is None
    assert all(p.exists() for p in kept)  # the finished job's image stays in the storage folder (its record is gone)


def test_a_jobs_task_records_evicted_fail_it_saying_so_and_a_retry_renders_it(farm_factory, tmp_path):
    """One key of a job lost (an eviction policy other than noeviction drops keys one by one): its tile
    hash gone, the claims dropped its stream entries as stale and the job stayed queued for ever. Now the
    first claim fails it naming the cause, and a retry (the API's) renders it whole; an API started on a
    Redis that may evict keys warns of it."""
    from farm_fixtures import assert_same_image, render_in_process

    farm = farm_factory(workers=0, lease=1.0)
    scene = tiny_scene(width=32, height=16, spp=4, seed=8)
    jid = farm.client.submit(scene)["id"]
    r = redis.Redis.from_url(farm.redis.url)
    assert r.delete(f"clfarm:job:{jid}:tiles") == 1  # what the eviction of that key leaves
    farm.add_worker()
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "failed" and "lost the records of the job's tiles" in job["error"] and "noeviction" in job["error"], job
    farm.client.retry(jid)
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "done", job
    assert job["counts"]["done"] == job["counts"]["total"] == 2, job["counts"]
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", render_in_process(scene))
    # the API warns at its start when Redis may evict its keys
    assert "maxmemory-policy" not in farm.log_tail("api", 200)
    r.config_set("maxmemory", str(1 << 30))
    r.config_set("maxmemory-policy", "allkeys-lru")
    farm.stop_api()
    farm.start_api()
    assert "Redis evicts keys when full (maxmemory-policy allkeys-lru" in farm.log_tail("api", 200)
