"""An ended big job's per-task clean-up in chunks (lua/cleanup.lua, `Queue.clean_up_more`) against a real
redis-server: a cancel or delete changes the job at once and visits only its first chunk of tasks; claims
skip the rest right away, a held tile's upload is refused, a retry mid-clean-up enqueues every unfinished
tile once, a delete mid-clean-up leaves nothing behind once its clean-up ends."""

from __future__ import annotations

import pytest
from farm_fixtures import redis_server  # noqa: F401
from test_queue_enqueue import queue, stream_tiles  # noqa: F401  (the fixture: chunks of 500)

from service.protocol.queue import Queue, connect

FIELDS = {"name": "t", "scene_sha256": "x", "width": 32, "height": 32, "spp": 1, "tile_size": 16}
BAND = "clfarm:tasks:050"
TILES = 6000


def big_job_part_enqueued(q: Queue) -> None:
    """6000 tiles, 1500 of them enqueued (the submit's chunk and two more); w1 holds tile 0."""
    q.heartbeat("w1", {"host": "test"})
    q.heartbeat("w2", {"host": "test"})
    q.submit("big", priority=50, tiles=TILES, fields=FIELDS)
    q.enqueue_more("big")
    q.enqueue_more("big")


def test_cancel_mid_enqueue_is_at_once_and_its_clean_up_goes_in_chunks(queue):
    big_job_part_enqueued(queue)
    held = queue.claim("w1")[0]
    assert held is not None and held.tile == 0
    assert queue.cancel("big") == "ok"
    job = queue.get_job("big", tiles=False)
    assert job.state.value == "cancelled"
    assert queue.r.hget("clfarm:job:big", "cleanup") == "500"  # the cancel visited one chunk only
    assert queue.cleaning_jobs() == ["big"] and queue.enqueuing_jobs() == []
    assert stream_tiles(queue) == [0, *range(500, 1500)]  # the held one stays (its worker drops it)
    for _ in range(20):  # claims skip the job's remaining tasks at once (and drop their entries)
        assert queue.claim("w2")[0] is None
    assert queue.complete("big", 0, held.fence, "w1", 0.1)[0] == "gone"  # the held tile's upload is refused
    assert queue.enqueue_more("big") == ("done", 0, 0)  # nothing enqueued after a cancel
    assert queue.clean_up_more("big") == ("more", TILES - 1000)
    queue.clean_up_all("big")
    assert queue.cleaning_jobs() == [] and not queue.r.hexists("clfarm:job:big", "cleanup")
    job = queue.get_job("big", tiles=True)
    assert (job.counts.cancelled, job.counts.queued, job.counts.rendering) == (TILES, 0, 0)
    assert {t.state.value for t in job.tiles} == {"cancelled"}
    assert stream_tiles(queue) == [0]  # only the entry still held by w1
    assert queue.clean_up_more("big") == ("done", 0)


def test_retry_mid_clean_up_enqueues_every_unfinished_tile_once(queue):
    big_job_part_enqueued(queue)
    tasks, _, _ = queue.claim_batch("w1", 9, "big")
    queue.complete_many("big", "w1", [(t.tile, t.fence, 0.0) for t in tasks])  # tiles 0-9 done
    assert queue.cancel("big") == "ok"
    for _ in range(5):  # claims drop some entries of tiles the clean-up has not reached
        assert queue.claim("w2")[0] is None
    assert queue.r.hexists("clfarm:job:big", "cleanup")
    assert queue.retry("big") == ("ok", TILES - 10)  # the clean-up ends first, then the retry
    assert queue.cleaning_jobs() == []
    assert queue.enqueue_all("big") == "done"
    claimed: list[int] = []
    while tasks := queue.claim_batch("w2", 64, "big")[0]:
        claimed += [t.tile for t in tasks]
    assert sorted(claimed) == list(range(10, TILES))  # each unfinished tile once, none lost
    assert queue.get_job("big", tiles=False).counts.rendering == TILES - 10


def test_delete_mid_clean_up_leaves_nothing_once_its_clean_up_ends(queue):
    big_job_part_enqueued(queue)
    assert queue.cancel("big") == "ok"
    assert queue.delete("big") == "ok"
    assert queue.get_job("big", tiles=False) is None  # gone at once for every reader
    assert queue.r.keys("clfarm:job:big*") == [] and queue.cleaning_jobs() == ["big"]
    assert queue.claim("w2")[0] is None  # its entries are skipped
    assert queue.clean_up_more("big") == ("more", TILES - 500)
    queue.clean_up_all("big")
    assert stream_tiles(queue) == [] and queue.r.keys("*big*") == [] and queue.cleaning_jobs() == []


def test_a_small_job_is_cleaned_up_by_its_cancel_and_delete_alone(queue):
    queue.submit("small", priority=50, tiles=400, fields=FIELDS)
    assert queue.cancel("small") == "ok"
    assert queue.get_job("small", tiles=False).counts.cancelled == 400
    assert queue.cleaning_jobs() == [] and stream_tiles(queue) == []
    assert queue.delete("small") == "ok"
    assert queue.r.keys("*small*") == [] and queue.cleaning_jobs() == []


def band_tiles(q: Queue, band: str) -> list[int]:
    return [int(f["tile"]) for _, f in q.r.xrange(band)] if q.r.exists(band) else []


def test_suspend_resume_and_priority_of_a_big_job_go_in_chunks(queue):
    queue.heartbeat("w1", {"host": "test"})
    queue.submit("big", priority=50, tiles=TILES, fields=FIELDS)
    assert queue.enqueue_all("big") == "done"
    held = queue.claim("w1")[0]
    assert held is not None and held.tile == 0
    assert queue.control_job("big", suspended=True)[0] == "ok"
    assert queue.get_job("big", tiles=False).suspended
    assert queue.r.hget("clfarm:job:big", "control") == "500"  # one chunk in the script
    assert queue.claim("w1", scan=8)[0] is None  # claims skip (park) a suspended job's entries at once
    queue.clean_up_all("big")
    assert stream_tiles(queue) == [0]  # only the held one
    assert queue.cleaning_jobs() == []
    # Resumed at a new priority before the pass ends: the pass starts over and ends with every queued tile once.
    assert queue.control_job("big", priority=80) == ("ok", 0, 0)  # suspended: nothing moves
    assert queue.control_job("big", suspended=False) == ("ok", 0, 499)  # the first chunk of the resume (tile 0 is held)
    assert queue.cleaning_jobs() == ["big"]
    assert queue.control_job("big", priority=60)[0] == "ok"  # mid-pass: the pass restarts at the new priority
    queue.clean_up_all("big")
    assert band_tiles(queue, BAND) == [0] and sorted(band_tiles(queue, "clfarm:tasks:060")) == list(range(1, TILES))
    assert band_tiles(queue, "clfarm:tasks:080") == []
    claimed = []
    while tasks := queue.claim_batch("w1", 64, "big")[0]:
        claimed += [t.tile for t in tasks]
    assert sorted(claimed) == list(range(1, TILES))  # every queued tile once, none lost
    assert queue.cleaning_jobs() == []


def test_a_cancel_mid_control_pass_stops_it(queue):
    queue.submit("big", priority=50, tiles=TILES, fields=FIELDS)
    queue.enqueue_all("big")
    queue.control_job("big", priority=70)
    assert queue.cancel("big") == "ok"
    assert not queue.r.hexists("clfarm:job:big", "control") and queue.cleaning_jobs() == ["big"]
    queue.clean_up_all("big")
    assert queue.get_job("big", tiles=False).counts.cancelled == TILES
    assert stream_tiles(queue) == [] and band_tiles(queue, "clfarm:tasks:070") == []


def test_a_big_job_failed_by_its_last_attempt_is_cleaned_up_in_chunks(redis_server):
    q = Queue(connect(redis_server.url), lease_seconds=30, enqueue_chunk=500, max_attempts=1)
    q.heartbeat("w1", {"host": "test"})
    q.submit("big", priority=50, tiles=TILES, fields=FIELDS)
    task = q.claim("w1")[0]
    assert task is not None and q.fail("w1", task, "boom", []) == "failed"
    assert q.get_job("big", tiles=False).state.value == "failed"
    assert q.cleaning_jobs() == ["big"] and q.claim("w1")[0] is None  # the rest skipped at once
    q.clean_up_all("big")
    job = q.get_job("big", tiles=False)
    assert (job.counts.failed, job.counts.cancelled, job.counts.queued) == (1, TILES - 1, 0)
    assert stream_tiles(q) == [] and q.cleaning_jobs() == []
    q.r.close()
