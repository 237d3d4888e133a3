"""Job and worker control in the Redis protocol (real redis-server): tags, priority after submit,
suspend/resume, worker drain/disable/remove. The farm-level tests (real API, real workers) are in
test_farm_control.py."""

from __future__ import annotations

import time

import pytest
from farm_fixtures import redis_server  # noqa: F401
from live_workers import heartbeating

from service.protocol.queue import Queue, connect

FIELDS = {"name": "t", "scene_sha256": "x", "width": 32, "height": 32, "spp": 1, "tile_size": 16}


@pytest.fixture
def queue(redis_server):
    q = Queue(connect(redis_server.url), lease_seconds=0.3, max_attempts=3, blocklist_failures=3)
    yield q
    q.r.close()


def drain_claims(q: Queue, worker: str, tags=()) -> list[tuple[str, int]]:
    got = []
    while True:
        task, _ = q.claim(worker, tags=tags)
        if task is None:
            return got
        got.append((task.job, task.tile))


def test_a_tagged_job_goes_only_to_a_worker_with_every_tag(queue):
    queue.submit("tagged", priority=90, tiles=3, fields={**FIELDS, "require_tags": "avx512,big-mem"})
    queue.submit("plain0", priority=10, tiles=2, fields=FIELDS)
    assert drain_claims(queue, "untagged") == [("plain0", 0), ("plain0", 1)]
    assert drain_claims(queue, "half", tags=["big-mem"]) == []
    assert drain_claims(queue, "both", tags=["avx512", "big-mem", "gpu"]) == [("tagged", n) for n in range(3)]
    job = queue.get_job("tagged")
    assert job.require_tags == ["avx512", "big-mem"] and job.counts.rendering == 3


def test_waiting_for_says_when_no_live_worker_has_the_tags(queue):
    queue.submit("tagged", priority=50, tiles=1, fields={**FIELDS, "require_tags": "big-mem"})
    queue.heartbeat("plain", {"host": "t"})
    [job] = queue.explain_waits([queue.get_job("tagged")])
    assert job.waiting_for == "no live worker has the tags it requires: big-mem"
    queue.heartbeat("big", {"host": "t", "tags": "big-mem"})
    assert queue.explain_waits([queue.get_job("tagged")])[0].waiting_for is None
    assert queue.control_worker("big", "disable") == "ok"
    assert "big-mem" in (queue.explain_waits([queue.get_job("tagged")])[0].waiting_for or "")


def test_a_priority_change_after_submit_reorders_the_queued_tasks(queue):
    queue.submit("first0", priority=50, tiles=2, fields=FIELDS)
    queue.submit("second", priority=50, tiles=2, fields=FIELDS)
    task, _ = queue.claim("w")
    assert (task.job, task.tile) == ("first0", 0)
    assert queue.control_job("second", priority=90) == ("ok", 2, 0)
    assert queue.get_job("second").priority == 90
    assert drain_claims(queue, "w") == [("second", 0), ("second", 1), ("first0", 1)]
    # The task in hand finishes where it was; a requeue goes to the new priority.
    queue.submit("third0", priority=60, tiles=1, fields=FIELDS)
    assert queue.control_job("first0", priority=70)[0] == "ok"
    assert queue.release("w", task) == "requeued"
    assert drain_claims(queue, "w") == [("first0", 0), ("third0", 0)]


def test_priority_of_an_ended_or_unknown_job_is_refused(queue):
    queue.submit("job000", priority=50, tiles=1, fields=FIELDS)
    assert queue.cancel("job000") == "ok"
    assert queue.control_job("job000", priority=10)[0] == "cancelled"
    assert queue.control_job("nosuch", suspended=True)[0] == "missing"
    with pytest.raises(ValueError, match="priority"):
        queue.control_job("job000", priority=101)


def test_a_suspended_job_hands_out_nothing_its_tasks_in_hand_finish_and_resume_goes_on(queue):
    queue.submit("job000", priority=50, tiles=3, fields=FIELDS)
    task, _ = queue.claim("w")
    assert queue.control_job("job000", suspended=True)[0] == "ok"
    job = queue.explain_waits([queue.get_job("job000")])[0]
    assert job.suspended and job.state == "running" and job.waiting_for.startswith("suspended")
    assert queue.claim("w")[0] is None
    assert queue.stats()["queue_depth"] == 0, "suspended tasks leave the streams"
    assert queue.renew("w", task) == "ok", "the task in hand keeps its lease"
    assert queue.complete("job000", task.tile, task.fence, "w", 0.1)[0] == "ok"
    # A failed task in hand is requeued, but parked by the next claim (no attempt charged).
    t2 = None
    assert queue.control_job("job000", suspended=False) == ("ok", 0, 2)
    t2, _ = queue.claim("w")
    assert queue.control_job("job000", suspended=True)[0] == "ok"
    assert queue.fail("w", t2, "boom", []) == "requeued"
    assert queue.claim("w")[0] is None
    assert queue.get_job("job000").counts.queued == 2
    assert queue.control_job("job000", suspended=False) == ("ok", 0, 2)
    got = drain_claims(queue, "w")
    assert sorted(got) == [("job000", 1), ("job000", 2)]
    assert queue.get_job("job000").tiles[t2.tile].attempts == 2, "only real claims count as attempts"


def test_a_takeover_of_a_suspended_jobs_task_parks_it(queue):
    queue.submit("job000", priority=50, tiles=1, fields=FIELDS)
    task, _ = queue.claim("dead")
    queue.control_job("job000", suspended=True)
    with heartbeating(queue, "live"):
        time.sleep(0.4)  # the dead worker's lease lapses while "live" heartbeats
        assert queue.claim("live")[0] is None
    tile = queue.get_job("job000").tiles[0]
    assert tile.state == "queued" and tile.worker is None
    queue.control_job("job000", suspended=False)
    assert queue.claim("live")[0].tile == 0


def test_drained_and_disabled_workers_claim_nothing_until_enabled(queue):
    queue.submit("job000", priority=50, tiles=2, fields=FIELDS)
    queue.heartbeat("w", {"host": "t"})
    assert queue.control_worker("w", "drain") == "ok"
    assert queue.claim_for("w")[0] is None and queue.claim_for("w")[2] == "draining"
    assert [w.state for w in queue.workers()] == ["draining"]
    assert queue.control_worker("w", "disable") == "ok"
    assert queue.claim_for("w")[2] == "disabled"
    assert queue.control_worker("w", "enable") == "ok"
    assert queue.claim("w")[0] is not None
    assert queue.control_worker("nobody", "drain") == "missing"


def test_offline_workers_are_removed_by_hand_and_automatically(redis_server):
    q = Queue(connect(redis_server.url), lease_seconds=0.2, forget_offline_seconds=0.6)
    q.heartbeat("gone", {"host": "t"})
    q.heartbeat("old", {"host": "t"})
    assert q.control_worker("gone", "remove") == "alive"
    with heartbeating(q, "live", every=0.05):
        time.sleep(0.25)
    assert [(w.id, w.state) for w in q.workers()] == [("live", "idle"), ("gone", "offline"), ("old", "offline")]
    assert q.control_worker("gone", "remove") == "ok"
    assert [w.id for w in q.workers()] == ["live", "old"]
    with heartbeating(q, "live", every=0.05):
        time.sleep(0.4)  # any heartbeat prunes those silent for worker_forget_seconds
    assert [w.id for w in q.workers()] == ["live"]
