"""The queue's frames against a real redis-server: frames handed out in order, one 'frame' answer per
frame, per-frame retry of a failed job and of a done one (service/protocol/frames.py)."""

from __future__ import annotations

import pytest
from farm_fixtures import redis_server  # noqa: F401

from service.protocol.frames import frame_index, frame_infos, sequence_fields
from service.protocol.queue import Queue, connect

FIELDS = {"name": "seq", "scene_sha256": "x", "width": 32, "height": 16, "spp": 1, "tile_size": 16}


@pytest.fixture
def queue(redis_server):
    q = Queue(connect(redis_server.url), lease_seconds=5, max_attempts=1, blocklist_failures=9)
    q.heartbeat("w1", {"host": "test"})
    yield q
    q.r.close()


def submit(q: Queue, jid: str = "seq000") -> None:
    """3 frames (scene frames 10, 12, 14) of 2 tiles: tile tasks 0..5."""
    q.submit(jid, priority=50, tiles=6, fields={**FIELDS, **sequence_fields(range(10, 15, 2), 2)})


def run(q: Queue, jid: str = "seq000") -> list[tuple[int, str]]:
    """Claim and complete every task in turn: (task, status)."""
    out = []
    while (task := q.claim("w1")[0]) is not None:
        out.append((task.tile, q.complete(jid, task.tile, task.fence, "w1", 0.1)[0]))
    return out


def test_frames_go_in_order_and_each_frames_last_tile_says_frame_once(queue):
    submit(queue)
    assert run(queue) == [(0, "ok"), (1, "frame"), (2, "ok"), (3, "frame"), (4, "ok"), (5, "finalize")]
    job = queue.get_job("seq000")
    assert (job.frames, job.frame_start, job.frame_step, job.frame_tiles) == (3, 10, 2, 2)
    assert [frame_index(job, k) for k in (10, 12, 14, 11, 16, 8)] == [0, 1, 2, None, None, None]
    assert queue.frame_done("seq000", 0) == "ok" and queue.frame_done("seq000", 0) == "duplicate"
    infos = frame_infos(job, queue.tiles_hash("seq000"), queue.frame_marks("seq000"))
    assert [(f.frame, f.state.value) for f in infos] == [(10, "done"), (12, "assembling"), (14, "assembling")]
    assert queue.get_job("seq000").frames_done == 1


def test_retry_frame_of_a_failed_job_renders_that_frame_and_returns_the_job_to_failed(queue):
    submit(queue)
    t0 = queue.claim("w1")[0]
    queue.complete("seq000", t0.tile, t0.fence, "w1", 0.1)
    t1 = queue.claim("w1")[0]
    assert queue.fail("w1", t1, "boom", []) == "failed"  # max_attempts=1: the job fails
    assert queue.get_job("seq000").state == "failed"
    assert queue.retry_frame("seq000", 2) == ("ok", 2), "frame index 2 had no tile done: both go"
    assert queue.get_job("seq000").state == "queued"
    assert run(queue) == [(4, "ok"), (5, "frame")], "only frame 14's tiles; the job is not finished"
    job = queue.get_job("seq000")
    assert job.state == "failed" and job.error, "back to failed, with its error, once the frame is through"
    assert queue.retry_frame("seq000", 0) == ("ok", 1), "frame 10: only its failed tile (its other one is done)"
    assert run(queue) == [(1, "frame")]
    assert queue.get_job("seq000").state == "failed", "frame 12's tiles are still cancelled"
    assert queue.retry_frame("seq000", 3)[0] == "no_frame"
    # The whole job's retry takes the rest; every frame done ends it.
    assert queue.retry("seq000")[0] == "ok"
    assert [s for _, s in run(queue)][-1] == "finalize"


def test_retry_frame_of_a_done_job_and_its_refusals(queue):
    submit(queue)
    run(queue)
    assert queue.retry_frame("seq000", 1)[0] == "assembling", "not while assembling"
    assert queue.finish_assembly("seq000", 1.0)
    assert queue.retry_frame("seq000", 1) == ("ok", 2)
    assert [s for _, s in run(queue)] == ["ok", "finalize"], "the job is done again once the frame is"
    queue.submit("still0", priority=50, tiles=2, fields=FIELDS)
    assert queue.retry_frame("still0", 0)[0] == "queued"
    assert queue.retry_frame("nope00", 0)[0] == "missing"
    assert queue.delete("seq000") == "assembling"
    queue.finish_assembly("seq000", 1.0)
    assert queue.delete("seq000") == "ok" and queue.frame_marks("seq000") == {}


def test_cancel_of_a_sequence_stops_every_frame(queue):
    submit(queue)
    task = queue.claim("w1")[0]
    queue.complete("seq000", task.tile, task.fence, "w1", 0.1)
    assert queue.cancel("seq000") == "ok"
    job = queue.get_job("seq000")
    infos = frame_infos(job, queue.tiles_hash("seq000"), queue.frame_marks("seq000"))
    assert [f.state.value for f in infos] == ["cancelled", "cancelled", "cancelled"]
    assert [f.counts.done for f in infos] == [1, 0, 0]
    assert queue.claim("w1")[0] is None, "nothing of it is handed out"


def test_frame_clock_reads_what_an_assembly_needs_of_the_job_and_the_redis_clock(queue):
    assert queue.frame_clock("nosuch") is None
    submit(queue)
    queued = queue.frame_clock("seq000")
    job = queue.get_job("seq000")
    assert (queued.frame_start, queued.frame_step, queued.started) == (10, 2, job.created_at), "queued: from its creation"
    before = queue.now()
    run(queue)
    clock, after = queue.frame_clock("seq000"), queue.now()
    running_at = queue.get_job("seq000").running_at
    assert running_at is not None and clock.started == running_at, "running: from its start"
    assert before <= clock.now <= after, "the Redis clock (the scripts' NOW), not the API host's"
    queue.submit("still0", priority=50, tiles=1, fields=FIELDS)
    assert queue.frame_clock("still0")[:2] == (1, 1), "a still: frame 1, step 1"
