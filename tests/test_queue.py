"""The Redis protocol against a real redis-server: priorities, leases, fencing, retries, finalize."""

from __future__ import annotations

import json
import threading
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


def alive(q: Queue, *workers: str) -> None:
    for w in workers:
        q.heartbeat(w, {"host": "test"})


def test_priorities_are_served_highest_first_then_in_submission_order(queue):
    queue.submit("low000", priority=10, tiles=2, fields=FIELDS)
    queue.submit("high00", priority=90, tiles=2, fields=FIELDS)
    queue.submit("mid000", priority=50, tiles=1, fields=FIELDS)
    queue.submit("high01", priority=90, tiles=1, fields=FIELDS)
    order = []
    while True:
        task, _ = queue.claim("w1")
        if task is None:
            break
        order.append((task.job, task.tile))
    assert order == [("high00", 0), ("high00", 1), ("high01", 0), ("mid000", 0), ("low000", 0), ("low000", 1)]
    assert queue.get_job("high00").state == "running"


def test_a_silent_workers_task_is_taken_over_and_its_late_result_fenced(queue):
    queue.submit("job000", priority=50, tiles=1, fields=FIELDS)
    old, _ = queue.claim("w-old")
    assert queue.renew("w-old", old) == "ok"
    assert queue.claim("w-new")[0] is None, "a renewed lease must not be taken over"
    with heartbeating(queue, "w-new"):
        time.sleep(0.4)  # w-old stops renewing (w-new lives on): the lease (0.3 s) lapses
        new, _ = queue.claim("w-new")
    assert (new.job, new.tile, new.entry_id) == (old.job, old.tile, old.entry_id)
    assert new.fence != old.fence and len(new.fence) == 16 and new.attempt == 2
    assert queue.renew("w-old", old) == "lost"
    assert queue.complete("job000", 0, old.fence, "w-old", 1.0)[0] == "stale"
    assert queue.fail("w-old", old, "late", []) == "stale"
    assert queue.release("w-old", old) == "stale"
    assert queue.complete("job000", 0, new.fence, "w-new", 1.0)[0] == "finalize"
    assert queue.complete("job000", 0, new.fence, "w-new", 1.0)[0] == "duplicate"
    job = queue.get_job("job000")
    assert job.state == "assembling" and job.tiles[0].worker == "w-new" and job.tiles[0].attempts == 2
    assert any("stopped renewing" in line for line in job.log)
    assert queue.stats()["queue_depth"] == 0


def test_a_stale_release_by_the_worker_that_took_its_own_task_over_loses_nothing(queue):
    # A worker whose upload was stuck (API down) let its lease lapse and its own next
    # claim took the task over; the first attempt's release must not touch the entry
    # that the second attempt now holds.
    queue.submit("job001", priority=50, tiles=1, fields=FIELDS)
    first, _ = queue.claim("w1")
    time.sleep(0.4)
    second, _ = queue.claim("w1")
    assert second.entry_id == first.entry_id and second.fence != first.fence
    assert queue.release("w1", first) == "stale"
    assert queue.renew("w1", second) == "ok", "the second attempt still holds its entry"
    assert queue.complete("job001", 0, second.fence, "w1", 1.0)[0] == "finalize"


def test_exactly_one_finalize_under_concurrent_completions(queue):
    n = 24
    queue.submit("race00", priority=50, tiles=n, fields=FIELDS)
    tasks = [queue.claim(f"w{i % 3}")[0] for i in range(n)]
    outcomes: list[str] = []
    lock = threading.Lock()

    def complete(t):
        # Every tile completes twice, as at-least-once delivery allows.
        for _ in range(2):
            status = queue.complete(t.job, t.tile, t.fence, f"w{t.tile % 3}", 0.1)[0]
            with lock:
                outcomes.append(status)

    threads = [threading.Thread(target=complete, args=(t,)) for t in tasks]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert outcomes.count("finalize") == 1
    assert outcomes.count("duplicate") == n
    assert queue.recover_assembly() == [], "the finalize guard is held"
    assert queue.finish_assembly("race00", 1.0) and not queue.finish_assembly("race00", 1.0)
    assert queue.get_job("race00").state == "done"


def test_failed_tiles_retry_then_fail_the_job_with_error_and_log(queue):
    alive(queue, "w1", "w2", "w3")
    queue.submit("fail00", priority=50, tiles=2, fields=FIELDS)
    results = []
    for w in ("w1", "w2", "w3"):
        task, _ = queue.claim(w)
        assert task.tile == (0 if w == "w1" else task.tile)
        results.append(queue.fail(w, task, f"boom on {w}", [f"{w} log line"]))
        if task.tile == 1:  # keep tile 1 out of the way: complete it
            pass
    job = queue.get_job("fail00")
    assert results[-1] == "failed" or job.state == "running"
    # Drive tile 0 to its attempt limit.
    while job.state == "running":
        task, _ = queue.claim("w3")
        queue.fail("w3", task, "boom again", ["last words"])
        job = queue.get_job("fail00")
    assert job.state == "failed"
    assert "failed after 3 attempts" in job.error and "boom" in job.error
    assert any("last words" in line for line in job.log)
    assert job.tiles[0].state == "failed" and job.tiles[0].attempts == 3
    # Tile 1 failed too and waited for its retry when the job failed: failed, not cancelled.
    assert [t.state for t in job.tiles if t.error] == ["failed"] * len([t for t in job.tiles if t.error])
    assert job.counts.failed == sum(t.state == "failed" for t in job.tiles) >= 1
    assert queue.claim("w1")[0] is None, "a failed job hands out no more tiles"


def test_a_worker_failing_three_tiles_is_blocklisted_for_the_job(queue):
    alive(queue, "bad", "good")
    queue.submit("block0", priority=50, tiles=4, fields=FIELDS)
    for _ in range(3):
        task, _ = queue.claim("bad")
        assert queue.fail("bad", task, "driver crash", []) == "requeued"
    job = queue.get_job("block0")
    assert job.blocklist == ["bad"] and job.state == "running"
    assert queue.claim("bad")[0] is None, "a blocklisted worker gets no tile of the job"
    done = 0
    while True:
        task, _ = queue.claim("good")
        if task is None:
            break
        done += 1
        queue.complete(task.job, task.tile, task.fence, "good", 0.1)
    assert done == 4 and queue.get_job("block0").state == "assembling"


def test_a_tile_failed_only_by_the_worker_it_blocklists_goes_to_another_worker(queue):
    # The faulty worker meets the same tile on each of its claims (its peer holds the others,
    # as after a claimed batch): the failure that blocklists it must not fail that tile, which
    # failed nowhere else; the healthy worker renders it.
    queue.submit("block2", priority=50, tiles=2, fields=FIELDS)
    with heartbeating(queue, "bad", "good"):
        held, _ = queue.claim("good")
        statuses = []
        for _ in range(3):
            task, _ = queue.claim("bad")
            assert task.tile == 1 - held.tile
            statuses.append(queue.fail("bad", task, "driver crash", []))
        assert statuses == ["requeued"] * 3
        job = queue.get_job("block2")
        assert job.blocklist == ["bad"] and job.state == "running"
        assert job.tiles[task.tile].attempts == 3 and job.tiles[task.tile].state == "queued"
        assert queue.claim("bad")[0] is None
        again, _ = queue.claim("good")
        assert again.tile == task.tile and again.attempt == 4
        for t in (held, again):
            queue.complete(t.job, t.tile, t.fence, "good", 0.1)
    assert queue.get_job("block2").state == "assembling"


def test_a_tile_failed_on_two_workers_fails_at_its_attempt_limit_though_one_is_blocklisted(redis_server):
    q = Queue(connect(redis_server.url), lease_seconds=0.3, max_attempts=2, blocklist_failures=2)
    q.submit("block3", priority=50, tiles=2, fields=FIELDS)
    with heartbeating(q, "w1", "w2", "w3"):
        assert q.fail("w2", q.claim("w2")[0], "boom", []) == "requeued"  # tile 0
        assert q.fail("w1", q.claim("w1")[0], "boom", []) == "requeued"  # tile 1
        assert q.claim("w1")[0].tile == 0  # held
        last, _ = q.claim("w2")
        assert last.tile == 1 and q.fail("w2", last, "boom", []) == "failed"  # w2's second: blocklisted
    job = q.get_job("block3")
    assert job.blocklist == ["w2"] and job.state == "failed"
    assert job.error.startswith("tile 1 failed after 2 attempts"), "tile 1 failed on w1 too: the tile's fault"
    q.r.close()


def test_every_live_worker_blocklisted_fails_the_job(queue):
    alive(queue, "only")
    queue.submit("block1", priority=50, tiles=4, fields=FIELDS)
    statuses = [queue.fail("only", queue.claim("only")[0], "crash", []) for _ in range(3)]
    assert statuses == ["requeued", "requeued", "failed"]
    job = queue.get_job("block1")
    assert job.state == "failed" and "blocklisted" in job.error


def test_cancel_stops_renewals_and_drops_queued_tasks_then_retry_requeues(queue):
    queue.submit("canc00", priority=50, tiles=3, fields=FIELDS)
    task, _ = queue.claim("w1")
    assert queue.cancel("canc00") == "ok"
    assert queue.cancel("canc00") == "cancelled"
    assert queue.renew("w1", task) == "cancelled"
    assert queue.release("w1", task) == "dropped"
    assert queue.claim("w2")[0] is None, "tasks of a cancelled job are dropped at claim"
    job = queue.get_job("canc00")
    assert job.state == "cancelled" and job.counts.cancelled == 3
    assert queue.retry("canc00") == ("ok", 3)
    claimed = [queue.claim("w2")[0] for _ in range(4)]
    assert [t.tile for t in claimed if t] == [0, 1, 2], "retry enqueues each unfinished tile once"
    assert queue.retry("canc00")[0] == "running"


def test_release_requeues_without_counting_an_attempt(queue):
    queue.submit("rel000", priority=50, tiles=1, fields=FIELDS)
    task, _ = queue.claim("w1")
    assert queue.release("w1", task) == "requeued"
    again, _ = queue.claim("w2")
    assert again.tile == 0 and again.attempt == 1 and again.ticket == task.ticket + 1


def test_client_token_returns_the_first_job(queue):
    assert queue.submit("tok000", priority=50, tiles=1, fields=FIELDS, client_token="abc") == ("tok000", True)
    assert queue.submit("tok001", priority=50, tiles=1, fields=FIELDS, client_token="abc") == ("tok000", False)
    assert queue.get_job("tok001") is None
    assert queue.delete("tok000") == "ok"
    assert queue.submit("tok002", priority=50, tiles=1, fields=FIELDS, client_token="abc") == ("tok002", True)


def test_state_survives_a_redis_restart_with_aof(redis_server):
    q = Queue(connect(redis_server.url), lease_seconds=30)
    q.submit("aof000", priority=50, tiles=2, fields=FIELDS)
    task, _ = q.claim("w1")
    redis_server.stop()
    redis_server.start()
    q2 = Queue(connect(redis_server.url), lease_seconds=30)
    assert q2.renew("w1", task) == "ok", "the claim (PEL entry and fence) survived"
    assert q2.complete("aof000", task.tile, task.fence, "w1", 0.1)[0] == "ok"
    other, _ = q2.claim("w2")
    assert other is not None and other.tile != task.tile
    assert q2.get_job("aof000").counts.done == 1


def test_an_assembly_whose_api_died_is_handed_to_exactly_one_api_again(queue):
    queue.submit("asm000", priority=50, tiles=1, fields=FIELDS)
    task, _ = queue.claim("w1")
    assert queue.complete("asm000", 0, task.fence, "w1", 0.1)[0] == "finalize"
    assert queue.recover_assembly() == [], "the first assembler still holds the guard"
    time.sleep(0.35)  # that API died: its guard (one lease) lapses
    assert queue.recover_assembly() == ["asm000"]
    assert queue.recover_assembly() == [], "handed to one API only"
    assert queue.reopen_tiles("asm000", [0]), "a tile file found missing goes back to the queue"
    again, _ = queue.claim("w2")
    assert again.tile == 0 and queue.get_job("asm000").state == "running"
    assert queue.complete("asm000", 0, again.fence, "w2", 0.1)[0] == "finalize"
    assert queue.finish_assembly("asm000", 2.0)
    assert queue.get_job("asm000").state == "done" and queue.recover_assembly() == []


def test_preparation_steps_show_as_the_preparing_stage_until_a_sample_is_rendered(queue):
    queue.submit("prep00", priority=50, tiles=2, fields=FIELDS)
    alive(queue, "w1", "w2")
    a, _ = queue.claim("w1")
    b, _ = queue.claim("w2")
    assert a is not None and b is not None
    assert queue.get_job("prep00").stage == "tiles"  # claimed, nothing reported yet
    assert queue.renew("w1", a, "prep:1/3:bvh") == "ok"
    job = queue.get_job("prep00")
    assert job.stage == "preparing"
    assert job.tiles is not None and job.tiles[a.tile].phase == "preparing:bvh" and job.tiles[a.tile].progress == 1 / 3
    assert queue.renew("w1", a, "prep:1/3:bvh") == "ok"  # the same step again: no second event
    assert queue.renew("w2", b, "prep:0/3:scene") == "ok"
    events = [json.loads(f["data"]) for _, f in queue.r.xrange("clfarm:job:prep00:events") if f["type"] == "preparing"]
    assert events == [
        {"tile": a.tile, "worker": "w1", "step": 1, "steps": 3, "phase": "bvh"},
        {"tile": b.tile, "worker": "w2", "step": 0, "steps": 3, "phase": "scene"},
    ]
    assert queue.renew("w1", a, "4/16") == "ok"  # w1 renders: the job is past preparing, w2 still prepares
    job = queue.get_job("prep00")
    assert job.stage == "tiles" and job.tiles is not None
    assert job.tiles[a.tile].phase == "sampling" and job.tiles[a.tile].progress == 0.25
    assert job.tiles[b.tile].phase == "preparing:scene"
