"""The per-task timeout (``tile_timeout_seconds``), with real worker processes.

* A tile whose kernel hangs (the faulty worker's render sleeps without ever
  looking at should_stop) stops being renewed at the timeout; the worker
  records the failure (an attempt), exits with code 75, and the local farm's
  supervisor starts it again; once the attempts are used up the job fails
  with "tile N exceeded tile_timeout_seconds".
* A slow tile that reaches its next sample pass is stopped there: the
  failure is recorded the same way and the worker lives on to render more.
"""

from __future__ import annotations

import os
import time

from farm_fixtures import REPO, TESTS, farm_factory, tiny_scene  # noqa: F401

from worker.loop import EXIT_TASK_TIMEOUT

FAULTY_ENV = {"PYTHONPATH": f"{TESTS}{os.pathsep}{REPO}"}


def test_a_hung_tile_times_out_its_worker_exits_and_the_supervisor_restarts_it(farm_factory):
    farm = farm_factory(workers=0, lease=2.0, tile_timeout_seconds=1.5, max_attempts=2, max_hung_recoveries=0)
    farm.add_worker(module="faulty_worker", FAULTY_TILES="none", FAULTY_HANG_TILES="0", CLFARM_WORKER_ID="hangs", **FAULTY_ENV)
    farm.wait_workers(1)
    jid = farm.client.submit(tiny_scene(spp=4))["id"]
    t0 = time.monotonic()
    assert farm.workers[0].wait(timeout=30) == EXIT_TASK_TIMEOUT
    exited = time.monotonic() - t0
    assert exited < 10, f"the worker took {exited:.1f} s to give up on a 1.5 s timeout"
    job = farm.client.job(jid)
    tile = job["tiles"][0]
    # Recorded as a timeout failure (not a lease takeover), one attempt used, back in the queue.
    assert tile["state"] == "queued" and tile["attempts"] == 1, tile
    assert "TaskTimeout: tile 0 exceeded tile_timeout_seconds=1.5" in tile["error"]
    assert not any("stopped renewing" in line for line in job["log"])
    assert "hangs" not in [w["id"] for w in farm.client.workers()], "the exiting worker deregistered"
    assert "exiting with code 75" in farm.log_tail("worker0", 40)
    # The supervisor (as `clfarm up` runs it) starts the worker again: it renders the
    # other tiles, hangs on tile 0 again, and the second timeout fails the job.
    farm.start_supervisor(interval=0.1)
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "failed", job
    assert job["error"].startswith("tile 0 failed after 2 attempts: TaskTimeout: tile 0 exceeded tile_timeout_seconds=1.5")
    assert [t["state"] for t in job["tiles"]] == ["failed", "done", "done", "done"], [t["error"] for t in job["tiles"]]
    deadline = time.monotonic() + 20
    while farm.restarts < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert farm.restarts == 2, "restarted after each of its two timeouts"
    assert farm.wait_workers(1)[0]["id"] == "hangs", "the restarted worker is back"


def test_a_slow_tile_stops_at_its_next_sample_pass_and_the_worker_lives_on(farm_factory):
    farm = farm_factory(workers=1, lease=2.0, tile_timeout_seconds=1.0, max_attempts=1)
    farm.wait_workers(1)
    slow = tiny_scene(width=32, height=32, tile=32, spp=65536)  # one tile, far longer than a second
    jid = farm.client.submit(slow)["id"]
    job = farm.wait_job(jid, timeout=30)
    assert job["state"] == "failed"
    assert job["error"].startswith("tile 0 failed after 1 attempts: TaskTimeout: tile 0 exceeded tile_timeout_seconds=1")
    tile = job["tiles"][0]
    assert tile["finished_at"] - tile["started_at"] < 4.0, "stopped at the timeout, not at the end of the render"
    assert farm.workers[0].poll() is None, "a render that returns between sample passes needs no restart"
    nxt = farm.client.submit(tiny_scene(spp=4))["id"]
    assert farm.wait_job(nxt, timeout=30)["state"] == "done"
