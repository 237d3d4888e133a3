"""A batch upload's completions in one script call (`Queue.complete_many`, lua/complete_batch.lua) against
a real redis-server: each tile completed exactly as its own `complete` would be (outcomes, counts,
events, stats), a stale or foreign tile inside a batch refused alone while the rest complete, a
duplicate answered as one, and bad input refused before anything changes."""

from __future__ import annotations

import json
import math
import time

import pytest
from farm_fixtures import redis_server  # noqa: F401
from live_workers import heartbeating

from service.protocol.frames import sequence_fields
from service.protocol.queue import Queue, connect

FIELDS = {"name": "cb", "scene_sha256": "x", "width": 32, "height": 16, "spp": 1, "tile_size": 16}


@pytest.fixture
def queue(redis_server):
    q = Queue(connect(redis_server.url), lease_seconds=0.3, max_attempts=3, blocklist_failures=9)
    for w in ("w1", "w2"):
        q.heartbeat(w, {"host": "test"})
    yield q
    q.r.close()


def _sequence(q: Queue, jid: str) -> None:
    """3 frames of 2 tiles: tile tasks 0..5."""
    q.submit(jid, priority=50, tiles=6, fields={**FIELDS, **sequence_fields(range(1, 4), 2)})


def _claim_all(q: Queue, jid: str, worker: str = "w1") -> list:
    tasks = []
    while (task := q.claim(worker, held=tasks)[0]) is not None:
        assert task.job == jid
        tasks.append(task)
    return tasks


def _events(q: Queue, jid: str) -> list[tuple[str, dict]]:
    """The job's events without their times (the two jobs' differ)."""
    out = []
    for _, f in q.r.xrange(f"clfarm:job:{jid}:events"):
        data = json.loads(f["data"])
        data.pop("seconds", None)
        out.append((f["type"], data))
    return out


def test_a_batch_completes_each_tile_as_its_own_completion_would(queue):
    _sequence(queue, "one000")
    one = [queue.complete("one000", t.tile, t.fence, "w1", 0.1 * (t.tile + 1)) for t in _claim_all(queue, "one000")]
    before = queue.r.hgetall("clfarm:stats")
    _sequence(queue, "bat000")
    tasks = _claim_all(queue, "bat000")
    batch = queue.complete_many("bat000", "w1", [(t.tile, t.fence, 0.1 * (t.tile + 1)) for t in tasks])
    assert batch == one == [("ok", 1, 6), ("frame", 2, 6), ("ok", 3, 6), ("frame", 4, 6), ("ok", 5, 6), ("finalize", 6, 6)]
    assert _events(queue, "bat000") == _events(queue, "one000")
    after = queue.r.hgetall("clfarm:stats")
    assert int(after["tiles_rendered"]) - int(before["tiles_rendered"]) == 6
    assert math.isclose(float(after["tile_seconds_sum"]) - float(before["tile_seconds_sum"]), 2.1)
    a, b = queue.get_job("one000"), queue.get_job("bat000")
    assert a is not None and b is not None and a.state == b.state == "assembling"
    assert [(t.state, t.worker, t.attempts) for t in a.tiles] == [(t.state, t.worker, t.attempts) for t in b.tiles]
    assert queue.complete_many("bat000", "w1", [(t.tile, t.fence, 0.1) for t in tasks[:2]]) == [("duplicate", 0, 0)] * 2
    assert queue.complete_many("bat000", "w1", []) == []


def test_a_stale_tile_in_a_batch_is_refused_alone_and_the_rest_complete(queue):
    queue.submit("stale0", priority=50, tiles=4, fields=FIELDS)
    tasks = _claim_all(queue, "stale0")
    with heartbeating(queue, "w1", "w2"):
        for _ in range(4):  # w1 renews all but tile 1, whose lease (0.3 s) lapses: w2 takes it over (a new fence)
            assert queue.renew_many("w1", [t for t in tasks if t.tile != 1]) == ["ok"] * 3
            time.sleep(0.1)
        taken = queue.claim("w2")[0]
    assert taken is not None and taken.tile == 1 and taken.fence != tasks[1].fence
    a, b, c, d = tasks
    forged = "0" * 16 if c.fence != "0" * 16 else "1" * 16
    batch = [(a.tile, a.fence, 0.1), (b.tile, b.fence, 0.1), (c.tile, forged, 0.1), (d.tile, d.fence, 0.1)]
    out = queue.complete_many("stale0", "w1", batch)
    assert [s for s, _, _ in out] == ["ok", "stale", "stale", "ok"]
    assert (out[0][1:], out[3][1:]) == ((1, 4), (2, 4))
    job = queue.get_job("stale0")
    assert job is not None and job.counts.done == 2
    assert [t.state for t in job.tiles] == ["done", "rendering", "rendering", "done"]
    assert job.tiles[1].worker == "w2" and job.tiles[1].attempts == 2
    # the taken-over tile completes for its new claimant only; the last one finalizes, once
    assert queue.complete_many("stale0", "w1", [(b.tile, taken.fence, 0.1)]) == [("stale", 0, 0)], "not w1's claim"
    assert queue.complete_many("stale0", "w2", [(b.tile, taken.fence, 0.1)]) == [("ok", 3, 4)]
    last = queue.complete_many("stale0", "w1", [(c.tile, c.fence, 0.1), (c.tile, c.fence, 0.1)])
    assert last == [("finalize", 4, 4), ("duplicate", 0, 0)]


def test_bad_input_in_a_batch_changes_nothing(queue):
    queue.submit("bad000", priority=50, tiles=2, fields=FIELDS)
    a, b = _claim_all(queue, "bad000")
    with pytest.raises(ValueError, match="seconds"):
        queue.complete_many("bad000", "w1", [(a.tile, a.fence, 0.1), (b.tile, b.fence, float("nan"))])
    prefix = [queue.prefix, "bad000", "w1", queue.lease_ms, "tile", 1, 1.0]
    assert queue.scripts.complete_batch(args=[*prefix, a.tile, a.fence, "0.1", b.tile, b.fence, "inf"])[0] == "invalid"
    assert queue.scripts.complete_batch(args=[*prefix, a.tile, a.fence])[0] == "invalid", "a triple cut short"
    assert queue.scripts.complete_batch(args=[*prefix, "x", a.fence, "0.1"])[0] == "invalid", "a task that is not a count"
    job = queue.get_job("bad000")
    assert job is not None and job.counts.done == 0 and [t.state for t in job.tiles] == ["rendering", "rendering"]
    assert queue.complete_many("bad000", "w1", [(a.tile, a.fence, 0.1), (b.tile, b.fence, 0.2)]) == [("ok", 1, 2), ("finalize", 2, 2)]
