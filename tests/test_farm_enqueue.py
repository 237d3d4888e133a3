"""A big job through the real API (service/api/enqueuer.py): the tiles after the submit's first chunk are
enqueued by the API in the background, an API killed with -9 mid-enqueue is continued by the restarted
one (every tile once), and a job enqueued in chunks renders to the end on a real worker."""

from __future__ import annotations

import os
import signal
import time

import pytest
from farm_fixtures import TestFarm, start_farm, tiny_scene

from service.protocol.queue import Queue, connect

BAND = "clfarm:tasks:050"


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    """One worker; the big job requires a tag it lacks, so it is never rendered."""
    with start_farm(tmp_path_factory.mktemp("enqueue"), workers=1, enqueue_chunk=50) as farm:
        yield farm


def wait_until(check, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while not (value := check()):
        assert time.monotonic() < deadline, f"{what} not within {timeout} s"
        time.sleep(0.005)
    return value


def test_an_api_killed_mid_enqueue_is_continued_by_its_restart_every_tile_once(farm: TestFarm):
    r = connect(farm.redis_url)
    total = (1024 // 8) ** 2  # 16 384 tiles of 8 px, never rendered (no workers)
    jid = farm.client.submit(tiny_scene(1024, 1024, tile=8), require_tags="no-such-worker")["id"]
    jk = f"clfarm:job:{jid}"
    wait_until(lambda: int(r.hget(jk, "enqueued") or 0) >= 1000, 60, "the API's enqueue under way")
    os.kill(farm.api.pid, signal.SIGKILL)
    farm.api.wait(10)
    cut = int(r.hget(jk, "enqueued") or total)
    assert 0 < cut < total, "the API was killed mid-enqueue"
    states = r.hmget(f"{jk}:tiles", [f"s:{n}" for n in range(total)])
    assert states == ["queued"] * cut + [None] * (total - cut)  # whole chunks: none half applied
    farm.start_api()
    wait_until(lambda: not r.hexists(jk, "enqueued"), 120, "the restarted API's enqueue done")
    # The worker's claims put the job's entries it may not take behind the others: the order changes, not the set.
    tiles = [int(f["tile"]) for _, f in r.xrange(BAND)]
    assert sorted(tiles) == list(range(total))  # every tile once across the kill
    tickets = r.hmget(f"{jk}:tiles", [f"t:{n}" for n in range(total)])
    assert set(tickets) == {"1"}  # each enqueued once
    assert farm.client.job(jid)["counts"]["queued"] == total
    assert farm.client.cancel(jid)["state"] == "cancelled"
    assert r.zcard("clfarm:enqueuing") == 0
    wait_until(lambda: r.xlen(BAND) == 0, 60, "the cancel's clean-up (the API's thread) done")
    r.close()


def test_an_api_killed_mid_clean_up_is_finished_by_its_restart(farm: TestFarm):
    r = connect(farm.redis_url)
    total = (256 // 8) ** 2  # 1024 tiles: 21 chunks of 50
    jid = farm.client.submit(tiny_scene(256, 256, tile=8), require_tags="no-such-worker")["id"]
    jk = f"clfarm:job:{jid}"
    wait_until(lambda: not r.hexists(jk, "enqueued"), 60, "the API's enqueue done")
    os.kill(farm.api.pid, signal.SIGKILL)
    farm.api.wait(10)
    # What a cancel leaves when its API dies right after it: the state changed, one chunk cleaned up.
    assert Queue(r, enqueue_chunk=50).cancel(jid) == "ok"
    assert r.hget(jk, "cleanup") == "50" and r.zrange("clfarm:cleaning", 0, -1) == [jid]
    farm.start_api()
    wait_until(lambda: not r.hexists(jk, "cleanup"), 60, "the restarted API's clean-up done")
    assert r.xlen(BAND) == 0 and r.zcard("clfarm:cleaning") == 0
    assert farm.client.job(jid)["counts"]["cancelled"] == total
    farm.client.delete(jid)
    assert not r.exists(jk)  # gone at once; its tile hash (1024 tiles > 50) goes in chunks, by the API's thread
    wait_until(lambda: r.keys(f"*{jid}*") == [], 60, "the delete's clean-up done")
    assert r.zcard("clfarm:deleting") == 0
    r.close()


def test_a_job_enqueued_in_chunks_renders_to_the_end(farm: TestFarm):
    scene = tiny_scene(64, 64, tile=8, spp=1)
    scene["animation"] = {"start": 1, "end": 3}
    job = farm.wait_job(farm.client.submit(scene)["id"], timeout=120)
    assert job["state"] == "done" and job["counts"]["done"] == 192  # 64 tiles × 3 frames, 50 a chunk
    assert [f["state"] for f in farm.client.frames(job["id"])["frames"]] == ["done"] * 3
