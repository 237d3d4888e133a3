"""The Redis protocol under hostile input and outages, against a real redis-server:
unguessable fences, the claimant check, numbers checked before any write, failed
tasks that stay failed, renews that tell "done" from "taken over", no takeover of
a worker's own task, and no attempt charged for an outage of Redis itself."""

from __future__ import annotations

import os
import signal
import time

import pytest
import redis
from farm_fixtures import redis_server  # noqa: F401
from live_workers import heartbeating

from service.protocol.queue import Queue, connect

FIELDS = {"name": "t", "scene_sha256": "x", "width": 32, "height": 32, "spp": 1, "tile_size": 16}
LEASE = 0.3


@pytest.fixture
def queue(redis_server):
    q = Queue(connect(redis_server.url), lease_seconds=LEASE, max_attempts=3, blocklist_failures=3)
    yield q
    q.r.close()


def events(q: Queue, job: str, kind: str) -> list[dict]:
    return [f for _, f in q.r.xrange(f"clfarm:job:{job}:events") if f["type"] == kind]


def wait_claim(q: Queue, worker: str, timeout: float = 20.0, **kw):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        task, _ = q.claim(worker, **kw)
        if task is not None:
            return task
        time.sleep(0.02)
    raise AssertionError(f"{worker} claimed nothing within {timeout} s")


# -- item 3: numbers are checked before any state changes ---------------------------------


@pytest.mark.parametrize("seconds", [float("nan"), float("inf"), -1.0])
def test_a_non_finite_tile_time_changes_nothing_and_the_job_still_finishes(queue, seconds):
    queue.submit("nan000", priority=50, tiles=1, fields=FIELDS)
    task, _ = queue.claim("w1")
    stats = queue.stats()
    with pytest.raises(ValueError, match="seconds"):
        queue.complete("nan000", 0, task.fence, "w1", seconds)
    # The script itself refuses it before its first write (a caller that skips the Python check).
    res = queue.scripts.complete(args=["clfarm", "nan000", 0, task.fence, "w1", repr(seconds), queue.lease_ms, "tile", "1.0"])
    assert res[0] == "invalid" and "seconds" in res[1]
    job = queue.get_job("nan000")
    assert job.state == "running" and job.tiles[0].state == "rendering" and job.counts.done == 0
    assert queue.stats()["tiles_rendered"] == stats["tiles_rendered"] and queue.stats()["tile_seconds_sum"] == stats["tile_seconds_sum"]
    assert queue.renew("w1", task) == "ok", "the entry is still pending: nothing was acked"
    assert queue.complete("nan000", 0, task.fence, "w1", 0.5)[0] == "finalize"
    with pytest.raises(ValueError, match="render_seconds"):
        queue.finish_assembly("nan000", float("nan"))
    assert queue.scripts.finish(args=["clfarm", "nan000", "nan"]) == "invalid" and queue.get_job("nan000").state == "assembling"
    assert queue.finish_assembly("nan000", 1.0) and queue.get_job("nan000").state == "done"


def test_scripts_with_bad_numbers_write_nothing(queue):
    queue.submit("bad000", priority=50, tiles=1, fields=FIELDS)
    before = queue.r.xpending("clfarm:tasks:050", "workers")["pending"]
    with pytest.raises(redis.ResponseError, match="claim"):
        queue.scripts.claim(args=["clfarm", "w1", "nan", 3, 64, "a" * 16, "b" * 16, ""])
    with pytest.raises(redis.ResponseError, match="fences"):
        queue.scripts.claim(args=["clfarm", "w1", 300, 3, 64, "a" * 16, "a" * 16, ""])
    assert queue.r.xpending("clfarm:tasks:050", "workers")["pending"] == before == 0, "nothing was read from the stream"
    with pytest.raises(redis.ResponseError, match="heartbeat"):
        queue.scripts.heartbeat(args=["clfarm", "w1", 3000, 3000, "inf", "host", "h"])
    assert not queue.r.exists("clfarm:worker:w1") and queue.r.zscore("clfarm:workers", "w1") is None
    assert queue.get_job("bad000").tiles[0].state == "queued"
    task, _ = queue.claim("w1")
    args = ["clfarm", "w1", "bad000", 0, task.fence, task.stream, task.entry_id, "boom", "[1, {}]", 3, 3, queue.lease_ms, "tile"]
    with pytest.raises(redis.ResponseError, match="log lines"):
        queue.scripts.fail(args=args)
    job = queue.get_job("bad000")
    assert job.tiles[0].state == "rendering" and job.tiles[0].error is None and job.log == []
    assert queue.renew("w1", task) == "ok", "its entry is still pending"


# -- item 4: fences are unguessable and only the claimant reports ---------------------------------


def test_fences_are_random_hex_and_differ_from_claim_to_claim(queue):
    queue.submit("fen000", priority=50, tiles=1, fields=FIELDS)
    fences = []
    for _ in range(20):
        task, _ = queue.claim("w1")
        fences.append(task.fence)
        assert queue.release("w1", task) == "requeued"
    assert all(len(f) == 16 and int(f, 16) >= 0 for f in fences)
    assert len(set(fences)) == 20, "every claim has its own fence"
    assert {int(f, 16) for f in fences}.isdisjoint(range(1, 1000)), "not a small counter"


def test_only_the_claimant_with_its_fence_renews_completes_fails_or_releases(queue):
    queue.submit("own000", priority=50, tiles=2, fields=FIELDS)
    mine, _ = queue.claim("w-a")
    assert queue.renew("w-b", mine) == "lost"
    assert queue.complete("own000", mine.tile, mine.fence, "w-b", 0.1)[0] == "stale"
    assert queue.fail("w-b", mine, "mine", []) == "stale"
    assert queue.release("w-b", mine) == "stale"
    assert queue.complete("own000", mine.tile, "0000000000000001", "w-a", 0.1)[0] == "stale", "a guessed fence"
    job = queue.get_job("own000")
    assert job.tiles[0].state == "rendering" and job.tiles[0].worker == "w-a" and job.tiles[0].attempts == 1 and job.counts.done == 0
    assert queue.renew("w-a", mine) == "ok"
    assert queue.complete("own000", mine.tile, mine.fence, "w-a", 0.1)[0] == "ok"
    assert queue.complete("own000", mine.tile, mine.fence, "w-b", 0.1)[0] == "stale", "not even a duplicate for another worker"
    assert queue.complete("own000", mine.tile, mine.fence, "w-a", 0.1)[0] == "duplicate"


# -- item 14: renew tells a finished upload from a takeover -----------------------------------------


def test_a_renew_after_the_workers_own_upload_is_done_and_after_a_takeover_lost(queue):
    queue.submit("ren000", priority=50, tiles=2, fields=FIELDS)
    first, _ = queue.claim("w1")
    assert queue.complete("ren000", first.tile, first.fence, "w1", 0.1)[0] == "ok"
    assert queue.renew("w1", first) == "done"
    second, _ = queue.claim("w1")
    with heartbeating(queue, "w2"):
        time.sleep(LEASE + 0.1)
        taken = wait_claim(queue, "w2")
    assert taken.tile == second.tile and taken.attempt == 2
    assert queue.renew("w1", second) == "lost"


# -- item 18: a task that failed is failed ---------------------------------------------------------


def test_the_tile_whose_failure_blocklists_the_last_worker_is_failed_not_cancelled(queue):
    queue.heartbeat("only", {"host": "test"})
    queue.submit("blk000", priority=50, tiles=4, fields=FIELDS)
    statuses = [queue.fail("only", queue.claim("only")[0], f"crash {i}", []) for i in range(3)]
    assert statuses == ["requeued", "requeued", "failed"]
    job = queue.get_job("blk000")
    assert job.state == "failed" and "blocklisted" in job.error
    states = {t.index: t.state for t in job.tiles}
    assert states == {0: "failed", 1: "failed", 2: "failed", 3: "cancelled"}, [(t.index, t.state, t.error) for t in job.tiles]
    assert job.counts.failed == 3 and job.counts.cancelled == 1
    assert job.tiles[2].error == "crash 2", "the tile keeps its own error"
    assert queue.retry("blk000") == ("ok", 4), "retry takes failed tiles back"


# -- item 13: the queue's own outage, and a worker's own task ----------------------------------------


def test_a_worker_never_takes_over_a_task_it_still_holds(queue):
    queue.submit("self00", priority=50, tiles=2, fields=FIELDS)
    with heartbeating(queue, "w1"):
        held, _ = queue.claim("w1")  # rendered; its upload is stuck, its lease lapses
        time.sleep(LEASE + 0.1)
        nxt, _ = queue.claim("w1", held=[held])
        assert nxt.tile != held.tile and nxt.attempt == 1, "the next tile, not its own lapsed one"
        assert queue.renew("w1", held) == "ok" and queue.get_job("self00").tiles[held.tile].attempts == 1
        assert events(queue, "self00", "takeover") == []
        # A restarted worker with the same id holds nothing: that entry is taken over.
        time.sleep(LEASE + 0.1)
        again = wait_claim(queue, "w1")
    assert again.tile in (held.tile, nxt.tile) and again.attempt == 2 and len(events(queue, "self00", "takeover")) == 1


def _freeze(server, seconds: float) -> None:
    os.kill(server.proc.pid, signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        os.kill(server.proc.pid, signal.SIGCONT)


def _kill_and_restart(server, seconds: float) -> None:
    server.proc.kill()
    server.proc.wait()
    server.proc = None
    time.sleep(seconds)
    server.start()


@pytest.mark.parametrize("outage", [_freeze, _kill_and_restart], ids=["sigstop", "kill-9"])
def test_an_outage_of_redis_longer_than_the_lease_charges_no_attempt(redis_server, outage):
    q = Queue(connect(redis_server.url), lease_seconds=LEASE, max_attempts=3)
    q.submit("out000", priority=50, tiles=3, fields=FIELDS)
    with heartbeating(q, "w1", "w2", "w-dead"):
        live, _ = q.claim("w1")
        dead, _ = q.claim("w-dead")  # this one really dies during the outage
    with heartbeating(q, "w1", "w2"):
        outage(redis_server, 2 * LEASE)
        # Right after Redis is back, another worker's claim takes over neither task...
        other, _ = q.claim("w2")
        assert other is not None and other.tile not in (live.tile, dead.tile) and other.attempt == 1
        assert q.clock()["outages"] >= 1
        # ... the live worker renews within its grace and keeps its task ...
        assert q.renew("w1", live) == "ok"
        assert q.complete("out000", live.tile, live.fence, "w1", 0.1)[0] == "ok"
        assert q.complete("out000", other.tile, other.fence, "w2", 0.1)[0] == "ok"
        # ... and the dead worker's task is taken over once the grace is over (that attempt counts).
        taken = wait_claim(q, "w2")
    assert taken.tile == dead.tile and taken.attempt == 2
    job = q.get_job("out000")
    assert job.tiles[live.tile].attempts == 1 and job.tiles[other.tile].attempts == 1
    assert [e for e in events(q, "out000", "takeover") if '"worker":"w1"' in e["data"] or '"previous":"w1"' in e["data"]] == []
    q.r.close()
