"""Claims of several tiles at once (`Queue.claim_batch`, claim.lua's `more`) against a real redis-server:
the tiles that follow in the queue, of the one job asked for and, in a sequence, of one frame; each
its own claim (fence, lease, attempt); what does not fit stays queued for the next claim; a worker
killed with tiles it never started loses them to their leases only; renew_many renews each."""

from __future__ import annotations

import time

import pytest
from farm_fixtures import redis_server  # noqa: F401
from live_workers import heartbeating

from service.protocol.frames import sequence_fields
from service.protocol.queue import MAX_CLAIM_BATCH, Queue, connect

FIELDS = {"name": "b", "scene_sha256": "x", "width": 64, "height": 16, "spp": 1, "tile_size": 16}


@pytest.fixture
def queue(redis_server):
    q = Queue(connect(redis_server.url), lease_seconds=1.0, max_attempts=5, blocklist_failures=9)
    for w in ("w1", "w2"):
        q.heartbeat(w, {"host": "test"})
    yield q
    q.r.close()


def test_a_batch_takes_the_following_tiles_of_its_job_only_each_a_claim_of_its_own(queue):
    queue.submit("jobA", priority=50, tiles=4, fields=FIELDS)
    queue.submit("jobB", priority=50, tiles=4, fields=FIELDS)
    tasks, _, _ = queue.claim_batch("w1", 10, "jobA")
    assert [(t.job, t.tile) for t in tasks] == [("jobA", 0), ("jobA", 1), ("jobA", 2), ("jobA", 3)], "not jobB's"
    assert all(t.attempt == 1 for t in tasks) and all(t.samples == (0, 1) for t in tasks)
    for t in tasks:
        assert queue.tile_fence("jobA", t.tile) == ("rendering", t.fence, "w1")
    # jobB's first tile was looked at, not taken: the next claim (another worker's) gets it
    other, _, _ = queue.claim_batch("w2", 1, "jobA")
    assert [(t.job, t.tile) for t in other] == [("jobB", 0)], "a batch of jobA's stops at jobB; w2 gets jobB's tile 0 alone"
    more, _, _ = queue.claim_batch("w2", 2, "jobB")
    assert [(t.job, t.tile) for t in more] == [("jobB", 1), ("jobB", 2), ("jobB", 3)]
    for t in tasks + other + more:
        assert queue.complete(t.job, t.tile, t.fence, "w1" if t.job == "jobA" else "w2", 0.1)[0] in ("ok", "finalize")
    assert queue.get_job("jobA").counts.done == 4 and queue.get_job("jobB").counts.done == 4
    with pytest.raises(ValueError, match="more"):
        queue.claim_batch("w1", MAX_CLAIM_BATCH, "jobA")


def test_a_sequence_batch_stays_in_its_frame(queue):
    queue.submit("seq", priority=50, tiles=9, fields={**FIELDS, **sequence_fields(range(1, 4), 3)})  # 3 frames of 3 tiles
    first, _, _ = queue.claim_batch("w1", 0, "")
    assert [t.tile for t in first] == [0]
    rest, _, _ = queue.claim_batch("w1", 8, "seq")
    assert [t.tile for t in rest] == [1, 2], "frame 0's last two tiles, not frame 1's"
    nxt, _, _ = queue.claim_batch("w2", 8, "seq")
    assert [t.tile for t in nxt] == [3, 4, 5]


def test_tiles_of_a_killed_batch_are_taken_over_each_on_its_lease_and_renew_many_keeps_them(queue):
    queue.submit("jobC", priority=50, tiles=3, fields=FIELDS)
    held, _, _ = queue.claim_batch("w1", 2, "jobC")
    assert [t.tile for t in held] == [0, 1, 2]
    # w1 renews all three in one round trip: nothing is taken over past the lease
    with heartbeating(queue, "w1", "w2"):
        for _ in range(4):  # 1.2 s in all, past the 1 s lease; each renewal 0.3 s after the last (0.7 s to spare)
            time.sleep(0.3)
            assert queue.renew_many("w1", held) == ["ok", "ok", "ok"]
        assert queue.claim("w2")[0] is None, "every tile is leased to w1"
    # w1 dies (no more renewals; w2 lives on): each tile is taken over by w2, with a new fence
    with heartbeating(queue, "w2"):
        time.sleep(1.2)  # past the lease
        taken = []
        deadline = time.monotonic() + 10.0  # (a loaded machine: the takeovers may come a little later)
        while len(taken) < 3 and time.monotonic() < deadline:
            task = queue.claim("w2")[0]
            if task is None:
                time.sleep(0.05)
            else:
                taken.append(task)
        assert queue.claim("w2")[0] is None, "nothing more to take"
    assert sorted(t.tile for t in taken) == [0, 1, 2]
    assert all(t.attempt == 2 for t in taken)
    assert {t.fence for t in taken}.isdisjoint({t.fence for t in held})
    assert queue.renew_many("w1", held) == ["lost", "lost", "lost"]
    # w1's late result is fenced off; w2's completes the job
    assert queue.complete("jobC", 0, held[0].fence, "w1", 0.1)[0] == "stale"
    assert [queue.complete("jobC", t.tile, t.fence, "w2", 0.1)[0] for t in sorted(taken, key=lambda t: t.tile)][-1] == "finalize"


def test_work_above_sees_a_higher_band_with_a_task_not_handed_out_only(queue):
    queue.submit("low", priority=10, tiles=3, fields=FIELDS)
    held, _, _ = queue.claim_batch("w1", 2, "low")
    assert len(held) == 3 and not queue.work_above(held[0].stream), "nothing above priority 10"
    queue.submit("high", priority=90, tiles=1, fields=FIELDS)
    assert queue.work_above(held[0].stream), "high's tile waits"
    task, _ = queue.claim("w2")
    assert task is not None and task.job == "high"
    assert not queue.work_above(held[0].stream), "high's band has only a tile handed out"
