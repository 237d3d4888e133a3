"""An outage of Redis itself, longer than the lease, mid-job: Redis frozen (SIGSTOP) and
killed with -9 (then restarted on the same AOF and socket), each three times, for
twice the lease, while three healthy workers render. The job ends done, no attempt
is charged to a live worker (every tile's attempts are 1), no worker takes its own
tile back, and the image is bit-identical to the in-process render.

Real redis-server, uvicorn, worker processes and kernels. Each tile sleeps a second
before its real render (tests/faulty_worker.py), so the job outlasts the six outages
on any machine: a faster machine cannot finish it early.
"""

from __future__ import annotations

import os
import signal
import time

import httpx
from farm_fixtures import REPO, TESTS, assert_same_image, farm_factory, render_in_process, tiny_scene  # noqa: F401

from service.protocol.queue import Queue, connect

FAULTY_ENV = {"PYTHONPATH": f"{TESTS}{os.pathsep}{REPO}"}
LEASE = 1.5  # outages of 3 s; a shorter lease leaves renewals little slack on 2 loaded cores
TILE_SLEEP = 1.0


def freeze(farm, seconds: float) -> None:
    os.kill(farm.redis.proc.pid, signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        os.kill(farm.redis.proc.pid, signal.SIGCONT)


def kill_and_restart(farm, seconds: float) -> None:
    farm.redis.proc.kill()
    farm.redis.proc.wait()
    farm.redis.proc = None
    time.sleep(seconds)
    farm.redis.start()  # the same AOF and socket


def job_when_answering(farm, job_id: str, timeout: float = 60.0) -> dict:
    """The job, once the API answers again (it is 503 while Redis is away)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return farm.client.job(job_id)
        except (httpx.HTTPError, RuntimeError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def test_redis_frozen_and_killed_longer_than_the_lease_charges_no_attempt(farm_factory, tmp_path):
    # 96 tiles of at least a second each: in an outage (2 leases) and the lease after it each of the
    # three workers finishes at most ~5, so the job is still running after the sixth (at most ~80).
    scene = tiny_scene(width=128, height=192, tile=16, spp=4, seed=9)
    farm = farm_factory(workers=0, lease=LEASE)
    for _ in range(3):
        farm.add_worker(module="faulty_worker", FAULTY_TILES="", FAULTY_TILE_SLEEP=str(TILE_SLEEP), **FAULTY_ENV)
    farm.wait_workers(3)
    jid = farm.client.submit(scene)["id"]
    outages = [freeze, kill_and_restart] * 3
    for k, outage in enumerate(outages):
        deadline = time.monotonic() + 60
        while True:  # every worker has a tile in hand
            job = job_when_answering(farm, jid)
            assert job["state"] == "running", f"the job ended before outage {k + 1}: {job['state']} {job['counts']}"
            if job["counts"]["rendering"] >= 3:
                break
            assert time.monotonic() < deadline, job["counts"]
            time.sleep(0.05)
        outage(farm, 2 * LEASE)
        job_when_answering(farm, jid)
        time.sleep(LEASE)  # the grace: a lease in which every live worker renews
    reference = render_in_process(scene)  # while the workers sleep through their last tiles
    job = farm.wait_job(jid, timeout=180)
    assert job["state"] == "done", job
    attempts = [t["attempts"] for t in job["tiles"]]
    assert attempts == [1] * len(attempts), [(t["index"], t["attempts"]) for t in job["tiles"] if t["attempts"] != 1]
    assert not any("stopped renewing" in line for line in job["log"]), job["log"]
    q = Queue(connect(farm.redis_url), lease_seconds=LEASE)
    try:
        assert q.clock()["outages"] >= len(outages), "each outage was seen as one"
        assert [f for _, f in q.r.xrange(f"clfarm:job:{jid}:events") if f["type"] == "takeover"] == []
    finally:
        q.r.close()
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", reference)
