"""Managing work and workers on a real farm (real Redis, real API over HTTP, real worker processes):
worker tags, priority after submit, suspend/resume, drain, disable/enable, removal of offline workers
(by hand and automatic), delete from the CLI, and hung tiles (no-progress timeout, device recovery).
The protocol-level cases are in test_queue_control.py.

The tests with a 2 s lease share one farm (each starts its own workers, stopped at its end:
`TestFarm.own_workers`); the CLI's commands run in this process (tests/inprocess_cli.py), the
workers table on a terminal of 80 columns (``COLUMNS``, which rich reads when it prints)."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator

import httpx
import pytest
from farm_fixtures import REPO, TESTS, TestFarm, farm_factory, start_farm, tiny_scene  # noqa: F401
from inprocess_cli import clfarm_in_process

FAULTY_ENV = {"PYTHONPATH": f"{TESTS}{os.pathsep}{REPO}"}


@pytest.fixture(scope="module")
def _lease2_farm(tmp_path_factory) -> Iterator[TestFarm]:
    with start_farm(tmp_path_factory.mktemp("lease2"), workers=0, lease=2.0) as farm:
        yield farm


@pytest.fixture
def lease2(_lease2_farm) -> Iterator[TestFarm]:
    """A farm with a 2 s lease and no workers but the test's own."""
    with _lease2_farm.own_workers() as farm:
        yield farm


def cli(url: str, *args: str, columns: int = 80):
    """`clfarm ARGS` against the farm at ``url``, in this process, on a terminal ``columns`` wide."""
    return clfarm_in_process(*args, env={"CLFARM_URL": url, "COLUMNS": str(columns)})


def until(what, timeout: float = 20.0, every: float = 0.05):
    deadline = time.monotonic() + timeout
    while True:
        got = what()
        if got:
            return got
        if time.monotonic() > deadline:
            raise AssertionError(f"not so after {timeout} s")
        time.sleep(every)


def worker_named(farm, wid: str) -> dict | None:
    return next((w for w in farm.client.workers() if w["id"] == wid), None)


def test_a_tagged_job_never_goes_to_an_untagged_worker_says_it_cannot_be_served_and_is_deleted_from_the_cli(lease2):
    farm = lease2
    farm.add_worker(CLFARM_WORKER_ID="plain")
    farm.wait_workers(1)
    tagged = farm.client.submit(tiny_scene(spp=2, name="tagged"), require_tags="big-mem")["id"]
    plain = farm.client.submit(tiny_scene(spp=2, seed=2, name="plain"))["id"]
    assert farm.wait_job(plain, timeout=30)["state"] == "done", "the untagged worker renders the untagged job"
    job = farm.client.job(tagged)
    assert job["state"] == "queued" and job["counts"]["queued"] == 4 and job["require_tags"] == ["big-mem"]
    assert job["waiting_for"] == "no live worker has the tags it requires: big-mem"
    listed = [j for j in farm.client.jobs()["jobs"] if j["id"] == tagged][0]
    assert listed["waiting_for"] == job["waiting_for"]
    status = cli(farm.url, "status", tagged)
    assert "requires worker tags: big-mem" in status.stdout and "no live worker has the tags" in status.stdout, status
    r = httpx.post(f"{farm.url}/v1/jobs", params={"require_tags": "big mem"}, json=tiny_scene())
    assert r.status_code == 422 and r.json()["errors"][0].startswith("require_tags: 'big mem' is not a tag")
    farm.add_worker(args=("worker", "--tags", "avx512,big-mem"), CLFARM_WORKER_ID="big")
    job = farm.wait_job(tagged, timeout=30)
    assert job["state"] == "done" and {t["worker"] for t in job["tiles"]} == {"big"}
    assert job["waiting_for"] is None
    assert worker_named(farm, "big")["tags"] == ["avx512", "big-mem"]
    # Delete from the CLI.
    r = cli(farm.url, "delete", tagged)
    assert r.exit_code == 0 and f"{tagged} deleted" in r.stdout, r
    assert httpx.get(f"{farm.url}/v1/jobs/{tagged}").status_code == 404
    r = cli(farm.url, "delete", tagged)
    assert r.exit_code == 2 and "not found" in r.stderr, r


def test_priority_after_submit_reorders_and_a_suspended_job_finishes_its_tiles_in_hand_only(lease2):
    farm = lease2
    # One worker whose tiles take at least 0.2 s: the order of their starts is the claim order.
    farm.add_worker(module="faulty_worker", FAULTY_TILES="none", FAULTY_TILE_SLEEP="0.2", CLFARM_WORKER_ID="one", **FAULTY_ENV)
    farm.wait_workers(1)
    first = farm.client.submit(tiny_scene(spp=1, tile=8, name="first"))["id"]  # 16 tiles: over 3 s
    until(lambda: farm.client.job(first)["counts"]["rendering"])
    second = farm.client.submit(tiny_scene(spp=1, seed=2, name="second"))["id"]
    third = farm.client.submit(tiny_scene(spp=1, seed=3, name="third"))["id"]
    assert farm.client.patch_job(third, priority=90)["priority"] == 90
    r = cli(farm.url, "priority", second, "70")
    assert r.exit_code == 0 and f"{second} priority 70" in r.stdout, r
    jobs = {j: farm.wait_job(j, timeout=40) for j in (first, second, third)}
    starts = lambda j: [t["started_at"] for t in jobs[j]["tiles"]]  # noqa: E731
    assert max(starts(third)) < min(starts(second)), "the job raised to 90 renders before the one raised to 70"
    assert max(starts(second)) < max(starts(first)), "and both before the rest of the job that was rendering (50)"
    # PATCH checks its body and the job's state.
    url = f"{farm.url}/v1/jobs/{third}"
    assert httpx.patch(url, json={"priority": 101}).json()["errors"][0].startswith("body.priority:")
    assert httpx.patch(url, json={"suspended": "yes"}).status_code == 422
    assert httpx.patch(url, json={"colour": 1}).json()["errors"][0].startswith("body.colour:")
    assert httpx.patch(url, json={"priority": 10}).status_code == 409
    assert httpx.patch(f"{farm.url}/v1/jobs/000000000000", json={"priority": 10}).status_code == 404
    # Suspend while a tile renders: it finishes, nothing else starts; resume goes on.
    job = farm.client.submit(tiny_scene(spp=1, seed=4, name="susp"))["id"]
    until(lambda: farm.client.job(job)["counts"]["rendering"])
    assert farm.client.patch_job(job, suspended=True)["suspended"] is True
    held = until(lambda: (lambda j: j if j["counts"]["rendering"] == 0 else None)(farm.client.job(job)))
    done_then = held["counts"]["done"]
    assert 1 <= done_then < 4 and held["suspended"] and held["waiting_for"].startswith("suspended")
    time.sleep(0.8)  # four tiles' worth of time
    r = cli(farm.url, "suspend", job)  # again: a no-op
    assert r.exit_code == 0 and f"{job} running, suspended" in r.stdout, r
    still = farm.client.job(job)
    assert still["counts"]["done"] == done_then and still["counts"]["rendering"] == 0 and still["state"] == "running"
    r = cli(farm.url, "resume", job)
    assert r.exit_code == 0 and f"{job} running, resumed" in r.stdout, r
    assert farm.wait_job(job, timeout=30)["state"] == "done"


def test_drain_disable_enable_and_removing_offline_workers(farm_factory):
    farm = farm_factory(workers=0, lease=1.0, worker_forget_seconds=6.0)
    slow = {"module": "faulty_worker", "FAULTY_TILES": "none", "FAULTY_TILE_SLEEP": "0.6", **FAULTY_ENV}
    drained = farm.add_worker(CLFARM_WORKER_ID="w-drain", **slow)
    farm.add_worker(CLFARM_WORKER_ID="w-other", **slow)
    farm.wait_workers(2)
    jid = farm.client.submit(tiny_scene(spp=1, tile=8))["id"]  # 16 tiles
    until(lambda: worker_named(farm, "w-drain")["tile"] is not None)
    tile = worker_named(farm, "w-drain")["tile"]
    assert farm.client.control_worker("w-drain", "drain")["state"] == "draining"
    assert drained.wait(timeout=20) == 0, "a drained worker exits with code 0"
    job = farm.client.job(jid)
    assert job["tiles"][tile]["state"] == "done" and job["tiles"][tile]["worker"] == "w-drain", "it finished its tile"
    assert worker_named(farm, "w-drain") is None, "and left the worker list"
    # Disable: the tile in hand goes back at once (no attempt charged), nothing more is claimed.
    farm.client.control_worker("w-other", "disable")
    until(lambda: worker_named(farm, "w-other")["tile"] is None)
    before = farm.client.job(jid)
    assert before["state"] == "running" and before["counts"]["rendering"] == 0
    assert before["waiting_for"] == "no live worker may claim it (none alive, or all draining or disabled)"
    assert worker_named(farm, "w-other")["state"] == "disabled"
    time.sleep(1.0)
    assert farm.client.job(jid)["counts"]["done"] == before["counts"]["done"]
    r = cli(farm.url, "workers", "enable", "w-other")
    assert r.exit_code == 0 and "w-other" in r.stdout, r
    job = farm.wait_job(jid, timeout=40)
    assert job["state"] == "done" and all(t["attempts"] == 1 for t in job["tiles"]), [t["attempts"] for t in job["tiles"]]
    # Offline workers: removed by hand (a live one is refused), and automatically after worker_forget_seconds.
    gone = farm.add_worker(CLFARM_WORKER_ID="w-gone")
    lost = farm.add_worker(CLFARM_WORKER_ID="w-lost")
    farm.wait_workers(3)
    assert httpx.delete(f"{farm.url}/v1/workers/w-gone").status_code == 409
    for proc in (gone, lost):
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    # both were killed at once, but their last heartbeats differ by up to an interval: wait for both
    until(lambda: all(worker_named(farm, w)["state"] == "offline" for w in ("w-gone", "w-lost")), timeout=10)
    assert farm.client.control_worker("w-gone", "remove") is None
    assert worker_named(farm, "w-gone") is None and worker_named(farm, "w-lost")["state"] == "offline"
    table = cli(farm.url, "workers")
    lines = table.stdout.splitlines()
    assert all(len(line) <= 80 for line in lines), table.stdout
    rows = [line.split()[0] for line in lines[1:] if line.strip()]
    assert rows == ["w-other", "w-lost"] and "offline" in lines[-1], ("live workers first", table.stdout)
    r = cli(farm.url, "workers", "remove", "w-gone")
    assert r.exit_code == 2 and "worker w-gone not found" in r.stderr, r
    until(lambda: worker_named(farm, "w-lost") is None, timeout=20)  # forgotten 6 s after its last heartbeat
    assert httpx.post(f"{farm.url}/v1/workers/w-lost/drain").status_code == 404


def test_a_hung_tile_fails_with_its_reason_and_the_worker_goes_on_with_a_fresh_device(lease2):
    farm = lease2
    # The stall limit and the attempts are the worker's settings (it fails the tile): its own environment.
    hung = {"CLFARM_TILE_STALL_SECONDS": "1.0", "CLFARM_MAX_ATTEMPTS": "1"}
    proc = farm.add_worker(
        module="faulty_worker", FAULTY_TILES="none", FAULTY_HANG_TILES="3", CLFARM_WORKER_ID="hangs", **hung, **FAULTY_ENV
    )
    farm.wait_workers(1)
    jid = farm.client.submit(tiny_scene(spp=2))["id"]  # four tiles; the last one hangs
    job = farm.wait_job(jid, timeout=30)
    assert job["state"] == "failed" and [t["state"] for t in job["tiles"]] == ["done", "done", "done", "failed"]
    assert "TaskTimeout: tile 3 made no progress for" in job["tiles"][3]["error"]
    assert job["error"].startswith("tile 3 failed after 1 attempts: TaskTimeout: tile 3 made no progress")
    assert "tile_stall_seconds=1" in job["error"]
    # The same process renders the next job (real kernels) on its fresh context and queue.
    nxt = farm.client.submit(tiny_scene(spp=2, tile=32, seed=5))["id"]  # one tile, index 0
    assert farm.wait_job(nxt, timeout=40)["state"] == "done"
    assert proc.poll() is None, "the worker lives on"
    assert until(lambda: worker_named(farm, "hangs")["hung_recoveries"] == 1, timeout=5)
    assert "fresh device context after a hung render" in farm.log_tail(farm.log_name(proc), 60)
