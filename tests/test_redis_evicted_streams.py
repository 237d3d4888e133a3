"""Both of a job's task records evicted (an eviction policy other than noeviction drops keys one by one): the
stream its tasks wait in (one per priority, shared by the jobs of that priority) and its tile hash. Before, no
claim ever met an entry of the job, so nothing failed it and it stayed queued (or running) for ever, and the
claims' XAUTOCLAIM on the vanished stream (NOGROUP) took the workers down. Now the API's recovery sweep fails
the job naming the cause, the workers go on, and a retry renders it whole. Real redis-server, API and worker
processes; the eviction is a DEL of the two keys."""

from __future__ import annotations

import redis
from farm_fixtures import assert_same_image, farm_factory, redis_server, render_in_process, slow_spp, tiny_scene  # noqa: F401
from test_queue_enqueue import queue  # noqa: F401  (the fixture: a Queue on a real redis-server)

from service.protocol.tasks import Stage

FIELDS = {"name": "t", "scene_sha256": "x", "width": 48, "height": 16, "spp": 1, "tile_size": 16}


def _evict_tasks(r: redis.Redis, jid: str) -> None:
    streams = [k.decode() for k in r.scan_iter("clfarm:tasks:*")]
    assert len(streams) == 1, streams  # every job here has the default priority
    assert r.delete(f"clfarm:job:{jid}:tiles", streams[0]) == 2


def _fails_then_renders_on_retry(farm, jid: str, scene: dict, out) -> None:
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "failed", job
    assert "lost the records of the job's tiles" in job["error"] and "noeviction" in job["error"], job
    farm.client.retry(jid)
    job = farm.wait_job(jid, timeout=90)
    assert job["state"] == "done", job
    assert job["counts"]["done"] == job["counts"]["total"], job["counts"]
    farm.client.fetch_image(jid, out)
    assert_same_image(out, render_in_process(scene))


def test_a_queued_jobs_stream_and_tile_hash_evicted_fail_it_and_a_retry_renders_it(farm_factory, tmp_path):
    farm = farm_factory(workers=0, lease=1.0)
    scene = tiny_scene(width=32, height=16, spp=4, seed=8)
    jid = farm.client.submit(scene)["id"]
    r = redis.Redis.from_url(farm.redis.url)
    _evict_tasks(r, jid)
    farm.add_worker()
    _fails_then_renders_on_retry(farm, jid, scene, tmp_path / "queued.exr")
    assert farm.workers[0].poll() is None, farm.log_tail("worker0")
    assert "NOGROUP" not in (farm.logs / "worker0.log").read_text()


def _a_job_rendering(farm_factory):
    """(farm, scene, job id, a Redis client): one worker (lease 1 s) rendering the first of the job's four tiles."""
    farm = farm_factory(workers=1, lease=1.0)
    farm.wait_workers(1)
    scene = tiny_scene(width=32, height=32, spp=slow_spp(0.5), seed=9)
    jid = farm.client.submit(scene)["id"]
    farm.wait_rendering(jid)
    return farm, scene, jid, redis.Redis.from_url(farm.redis.url)


def test_a_running_jobs_stream_and_tile_hash_evicted_fail_it_and_a_retry_renders_it(farm_factory, tmp_path):
    farm, scene, jid, r = _a_job_rendering(farm_factory)
    _evict_tasks(r, jid)  # a tile in a worker's hands, the others queued: all their entries gone
    _fails_then_renders_on_retry(farm, jid, scene, tmp_path / "running.exr")
    assert farm.workers[0].poll() is None, farm.log_tail("worker0")
    assert "NOGROUP" not in (farm.logs / "worker0.log").read_text()


def test_the_sweep_pages_through_the_active_jobs_and_fails_only_those_that_lost_records(queue):
    """`Queue.fail_lost_jobs` in pages of 2 over 7 jobs (queued, running, cancelled): each active job looked at once a
    round, the one whose tile hash is gone failed (its tiles cancelled), the others as they were."""
    queue.heartbeat("w1", {"host": "test"})
    for i in range(7):
        queue.submit(f"j{i}", priority=50, tiles=3, fields=FIELDS)
    running = queue.claim("w1")[0]  # a tile of j0: j0 is running
    assert running is not None and running.job == "j0"
    queue.cancel("j2")
    assert queue.r.delete("clfarm:job:j5:tiles", "clfarm:job:j2:tiles", "clfarm:job:j0:photons") == 2  # j0 has none
    cursors, failed = [], []
    cursor = 0
    for _ in range(10):
        cursor, page, requeued = queue.fail_lost_jobs(cursor, count=2)
        assert requeued == {}
        cursors.append(cursor)
        failed += page
        if cursor == 0:
            break
    assert failed == ["j5"]
    assert cursors == [2, 5, 7, 0]  # the seqs of the pages' last jobs (j2, seq 3, is cancelled), then the end
    states = {j: queue.get_job(j, tiles=False).state.value for j in (f"j{i}" for i in range(7))}
    assert states == {"j0": "running", "j1": "queued", "j2": "cancelled", "j3": "queued", "j4": "queued", "j5": "failed", "j6": "queued"}
    job = queue.get_job("j5", tiles=True)
    assert "lost the records of the job's tiles" in job.error and job.counts.cancelled == 3, job
    assert queue.fail_lost_jobs(0, count=100) == (0, [], {})  # a failed job is no longer swept


def _evict_stream_alone(r: redis.Redis) -> str:
    streams = [k.decode() for k in r.scan_iter("clfarm:tasks:*")]
    assert len(streams) == 1, streams  # every job here has the default priority
    assert r.delete(streams[0]) == 1
    return streams[0]


def _renders_whole(farm, jid: str, scene: dict, out) -> None:
    job = farm.wait_job(jid, timeout=90)
    assert job["state"] == "done", (job, farm.log_tail("worker0"))
    assert job["counts"]["done"] == job["counts"]["total"], job["counts"]
    farm.client.fetch_image(jid, out)
    assert_same_image(out, render_in_process(scene))


def test_a_queued_jobs_stream_evicted_alone_is_queued_again_and_renders(farm_factory, tmp_path):
    """The stream gone, the tile hash kept: the sweep finds the job's entries gone and enqueues its tiles again (before,
    nothing met the job and it stayed queued for ever). A second job submitted after the eviction makes the stream
    again (empty of the first job's entries): the first is queued again all the same."""
    farm = farm_factory(workers=0, lease=1.0)
    first = tiny_scene(width=32, height=16, spp=4, seed=8)
    jid = farm.client.submit(first)["id"]
    r = redis.Redis.from_url(farm.redis.url)
    _evict_stream_alone(r)
    second = tiny_scene(width=16, height=16, spp=2, seed=3)
    jid2 = farm.client.submit(second)["id"]  # the stream made again, with this job's tile only
    farm.add_worker()
    _renders_whole(farm, jid, first, tmp_path / "first.exr")
    tiles = farm.client.job(jid, tiles=True)["tiles"]
    assert len(tiles) == 2 and all(t["attempts"] == 1 for t in tiles), tiles
    _renders_whole(farm, jid2, second, tmp_path / "second.exr")
    assert farm.workers[0].poll() is None, farm.log_tail("worker0")


def test_a_running_jobs_stream_evicted_alone_is_queued_again_and_renders(farm_factory, tmp_path):
    """A tile in a worker's hands (its claim went with the stream) and the others queued: all are rendered, the
    tile taken from the worker is not charged to it."""
    farm, scene, jid, r = _a_job_rendering(farm_factory)
    _evict_stream_alone(r)
    _renders_whole(farm, jid, scene, tmp_path / "running.exr")
    tiles = farm.client.job(jid, tiles=True)["tiles"]
    assert len(tiles) == 4 and all(t["attempts"] == 1 for t in tiles), tiles
    assert farm.workers[0].poll() is None, farm.log_tail("worker0")
    assert "NOGROUP" not in (farm.logs / "worker0.log").read_text()


def test_the_sweep_enqueues_again_the_tasks_whose_stream_went_and_only_those(queue):
    """`Queue.fail_lost_jobs` after a DEL of the task stream alone: the queued tiles and the one in a worker's hands
    are enqueued again once (the held one's attempt given back), its holder's renewal hears 'lost'; a job submitted
    after the loss (its stream made again) is left as it is, and a second sweep finds nothing."""
    queue.heartbeat("w1", {"host": "test"})
    queue.submit("j0", priority=50, tiles=3, fields=FIELDS)
    held = queue.claim("w1")[0]
    assert held is not None and held.job == "j0"
    queue.submit("j1", priority=50, tiles=2, fields=FIELDS)
    assert queue.r.delete("clfarm:tasks:050") == 1
    queue.submit("j2", priority=50, tiles=2, fields=FIELDS)  # the stream made again: j2's entries, not j0's or j1's
    cursor, failed, requeued = queue.fail_lost_jobs(0, count=100)
    assert (cursor, failed, requeued) == (0, [], {"j0": 3, "j1": 2})
    assert queue.renew("w1", held) == "lost"
    assert queue.fail_lost_jobs(0, count=100) == (0, [], {})
    job = queue.get_job("j0", tiles=True)
    assert job.counts.queued == 3 and job.counts.rendering == 0, job.counts
    claimed = []
    while (task := queue.claim("w2")[0]) is not None:
        claimed.append((task.job, task.tile, task.attempt))
    assert sorted(claimed) == sorted([("j0", n, 1) for n in range(3)] + [("j1", n, 1) for n in range(2)] + [("j2", n, 1) for n in range(2)])


def test_a_task_streams_consumer_group_destroyed_is_made_again_and_its_held_tasks_enqueued_again(queue):
    """`XGROUP DESTROY` of the workers' group (by hand: eviction takes keys, not groups), a tile in a worker's hands:
    every claim and renewal met NOGROUP (a script error: a worker's claim took it down). Now a claim
    makes the group again (the stream's entries are delivered again, stale ones dropped), the held tile among them,
    not charged again; its holder's renewal hears 'lost', the sweep finds nothing lost, and every tile is claimed
    once."""
    queue.heartbeat("w1", {"host": "test"})
    queue.submit("j0", priority=50, tiles=3, fields=FIELDS)
    held = queue.claim("w1")[0]
    assert held is not None
    queue.r.xgroup_destroy("clfarm:tasks:050", "workers")
    assert queue.renew("w1", held) == "lost"
    first = queue.claim("w2")[0]  # the group made again: the stream's entries are delivered again
    assert (first.job, first.tile) == (held.job, held.tile)
    assert queue.fail_lost_jobs(0, count=100) == (0, [], {})
    claimed = [(first.job, first.tile, first.attempt)]
    while (task := queue.claim("w2")[0]) is not None:
        claimed.append((task.job, task.tile, task.attempt))
    assert sorted(claimed) == [("j0", n, 1) for n in range(3)], claimed


def test_a_photon_jobs_stream_evicted_in_its_photon_pass_gets_its_photon_tasks_enqueued_again(queue):
    """The photon tasks (the job's prerequisites) lose their entries with the stream, one in a worker's hands: the sweep
    enqueues the photon tasks again (the gather tiles, waiting, have no entries to lose), and they open as before."""
    queue.heartbeat("w1", {"host": "test"})
    stages = [Stage("photon", 3, "photons"), Stage("tile", 2, "gather", after="photon")]
    queue.submit("p0", priority=50, fields=FIELDS, stages=stages)
    held = queue.claim("w1")[0]
    assert held is not None and held.kind == "photon"
    assert queue.r.delete("clfarm:tasks:050") == 1
    assert queue.fail_lost_jobs(0, count=100) == (0, [], {"p0": 3})
    photons = []
    while (task := queue.claim("w2")[0]) is not None:
        photons.append((task.kind, task.tile, task.attempt))
        assert queue.complete(task.job, task.tile, task.fence, "w2", 0.1, task.kind)[0] in ("ok", "frame", "finalize")
    assert sorted(photons[:3]) == [("photon", n, 1) for n in range(3)], photons
    assert sorted(photons[3:]) == [("tile", n, 1) for n in range(2)], photons
