"""A big job's tiles enqueued in chunks (service/protocol/enqueueing.py) against a real redis-server:
every tile handed out once and in order, whoever continues the enqueue; cancel, retry, delete and
suspension of a job partly enqueued."""

from __future__ import annotations

import threading

import pytest
from farm_fixtures import redis_server  # noqa: F401

from service.protocol.queue import Queue, connect

FIELDS = {"name": "t", "scene_sha256": "x", "width": 32, "height": 32, "spp": 1, "tile_size": 16}
BAND = "clfarm:tasks:050"


@pytest.fixture
def queue(redis_server):
    q = Queue(connect(redis_server.url), lease_seconds=30, enqueue_chunk=500)
    yield q
    q.r.close()


def stream_tiles(q: Queue) -> list[int]:
    """The tile of every entry in the priority-50 stream, in stream order."""
    return [int(fields["tile"]) for _, fields in q.r.xrange(BAND)] if q.r.exists(BAND) else []


def test_a_big_job_is_enqueued_chunk_by_chunk_and_every_tile_is_claimed_once_in_order(queue):
    queue.heartbeat("w1", {"host": "test"})
    queue.submit("big", priority=50, tiles=6000, fields=FIELDS)
    assert stream_tiles(queue) == list(range(500))  # the submit enqueued the first chunk only
    job = queue.get_job("big", tiles=False)
    assert job.counts.queued == 6000 and job.counts.total == 6000  # the rest count as queued
    assert queue.enqueuing_jobs() == ["big"] and queue.tiles_to_enqueue("big")
    claimed: list[int] = []
    chunks = 0
    while True:
        tasks, _, _ = queue.claim_batch("w1", 64, "big")
        if not tasks:  # the queue ran dry: the next chunk
            status, count, left = queue.enqueue_more("big")
            chunks += 1
            assert count <= 500
            if status == "done" and count == 0:
                break
            continue
        claimed += [t.tile for t in tasks]
        assert all(s == "ok" or s == "finalize" for s, _, _ in queue.complete_many("big", "w1", [(t.tile, t.fence, 0.0) for t in tasks]))
    assert claimed == list(range(6000))  # each once, in index (= frame) order
    assert chunks == 12  # 11 chunks after the submit's, then the call that found nothing left
    job = queue.get_job("big", tiles=False)
    assert job.state.value == "assembling" and job.counts.done == 6000
    assert queue.enqueuing_jobs() == [] and not queue.tiles_to_enqueue("big")


def test_two_enqueuers_at_once_enqueue_every_tile_exactly_once(queue):
    """An API's thread and another API's recovery (or the same API restarted) continuing one job."""
    queue.submit("big", priority=50, tiles=5000, fields=FIELDS)
    threads = [threading.Thread(target=queue.enqueue_all, args=("big",)) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert stream_tiles(queue) == list(range(5000))
    assert queue.r.hget("clfarm:job:big:tiles", "t:4999") == "1"  # one ticket: enqueued once
    assert queue.enqueue_more("big") == ("done", 0, 0)


def test_cancel_mid_enqueue_stops_it_and_retry_enqueues_every_unfinished_tile_again(queue):
    queue.heartbeat("w1", {"host": "test"})
    queue.submit("big", priority=50, tiles=3000, fields=FIELDS)
    queue.enqueue_more("big")
    tasks, _, _ = queue.claim_batch("w1", 9, "big")
    queue.complete_many("big", "w1", [(t.tile, t.fence, 0.0) for t in tasks])  # tiles 0-9 done
    assert queue.cancel("big") == "ok"
    queue.clean_up_all("big")  # the tiles after the cancel's first chunk (tests/test_queue_cleanup.py)
    job = queue.get_job("big", tiles=True)
    assert (job.counts.done, job.counts.cancelled, job.counts.queued) == (10, 2990, 0)
    assert {t.state.value for t in job.tiles[10:]} == {"cancelled"}  # those never enqueued too
    assert queue.enqueue_more("big") == ("done", 0, 0)  # nothing enqueued after a cancel
    assert stream_tiles(queue) == [] and queue.enqueuing_jobs() == []
    assert queue.retry("big") == ("ok", 2990)
    assert stream_tiles(queue) == list(range(10, 500))  # the first chunk of tiles [0, 500)
    assert queue.enqueue_all("big") == "done"
    assert stream_tiles(queue) == list(range(10, 3000))
    job = queue.get_job("big", tiles=False)
    assert (job.counts.done, job.counts.queued, job.counts.cancelled) == (10, 2990, 0)


def test_delete_mid_enqueue_leaves_nothing_behind(queue):
    queue.submit("big", priority=50, tiles=3000, fields=FIELDS)
    queue.enqueue_more("big")
    assert queue.delete("big") == "ok"
    assert queue.enqueue_more("big")[0] == "gone"
    assert queue.enqueuing_jobs() == [] and queue.r.keys("clfarm:job:big*") == []
    queue.clean_up_all("big")  # the stream entries of the tiles after the first chunk
    assert stream_tiles(queue) == [] and queue.r.keys("*big*") == []


def test_a_suspended_job_enqueues_nothing_until_resumed(queue):
    queue.submit("big", priority=50, tiles=1500, fields=FIELDS)
    queue.control_job("big", suspended=True)
    assert queue.enqueue_more("big") == ("suspended", 0, 0)
    assert stream_tiles(queue) == []
    queue.control_job("big", suspended=False, priority=70)  # the rest go to the new priority's stream
    assert queue.enqueue_all("big") == "done"
    assert [int(f["tile"]) for _, f in queue.r.xrange("clfarm:tasks:070")] == list(range(1500))
    assert queue.get_job("big", tiles=False).counts.queued == 1500


def test_the_chunk_must_be_a_whole_number_at_least_one(queue):
    queue.submit("big", priority=50, tiles=10, fields=FIELDS)
    with pytest.raises(ValueError, match="chunk"):
        queue.enqueue_more("big", 0)
    with pytest.raises(ValueError, match="enqueue_chunk"):
        Queue(queue.r, enqueue_chunk=0)
