"""The final frame's assembly when Redis goes away under it (a real redis-server): the job is
not failed for it, and the recovery assembles it once the assembly's guard has lapsed.

Before: `Assembler._finalize_logged` treated every exception as the frame's own failure, so a
connection lost mid-assembly (Redis killed and restarted by `clfarm up`'s supervisor) failed a
job whose every tile was rendered, as soon as Redis answered the abort."""

from __future__ import annotations

import json
import time

import numpy as np
import redis
from farm_fixtures import redis_server, tiny_scene  # noqa: F401

from service.api.assembly import Assembler
from service.protocol.queue import Queue, connect
from service.protocol.tile_result import TileResult
from service.scene import tile_grid, validate_scene
from service.scene.tiles import splat_region
from service.settings import Settings
from service.storage import Storage

JOB = "outage000001"


class ConnectionLostOnce(Queue):
    """The queue whose first job read meets the connection closed by the server, as redis-py
    raises it when redis-server is killed mid-command (a kill cannot be timed to one call)."""

    lost = False

    def get_job(self, *args, **kw):
        if not self.lost:
            self.lost = True
            raise redis.ConnectionError("Connection closed by server.")
        return super().get_job(*args, **kw)


def stored_tile(storage: Storage, scene: dict, n: int, job: str = JOB) -> None:
    film = validate_scene(scene).film
    tile = tile_grid(film)[n]
    region = splat_region(tile, film)
    result = TileResult(
        tile=tile,
        region=region,
        sum_wl=np.full((region.height, region.width, 4), 0.5, np.float32),
        sum_w=np.ones((region.height, region.width), np.float32),
        aov_sum=np.zeros((tile.height, tile.width, 7), np.float32),
        aov_count=np.ones((tile.height, tile.width), np.float32),
        samples=tile.pixels,
        seconds=0.1,
    )
    path = storage.tile_path(job, n)
    path.parent.mkdir(parents=True, exist_ok=True)
    result.write_exr(path, film.width, film.height)


def test_a_connection_lost_mid_assembly_leaves_the_job_to_the_recovery(redis_server, tmp_path):
    scene = tiny_scene(width=16, height=16, tile=16, spp=1)
    storage = Storage(tmp_path / "store")
    storage.ensure()
    storage.put_scene(JOB, json.dumps(scene))
    stored_tile(storage, scene, 0)
    queue = ConnectionLostOnce(connect(redis_server.url), lease_seconds=0.3)
    fields = {"name": "t", "scene_sha256": "x", "width": 16, "height": 16, "spp": 1, "tile_size": 16}
    queue.submit(JOB, priority=50, tiles=1, fields=fields)
    task, _ = queue.claim("w1")
    assert queue.complete(JOB, 0, task.fence, "w1", 0.1)[0] == "finalize"
    assembler = Assembler(queue, storage, Settings())
    try:
        assembler._finalize_logged(JOB)
        assert queue.lost, "the fault was met"
        job = queue.get_job(JOB, tiles=False)
        assert job.state == "assembling", (job.state, job.error)
        deadline = time.monotonic() + 30
        while not (taken := assembler.recover()):  # once the first assembly's guard (one lease) lapses
            assert time.monotonic() < deadline, "the recovery never took the assembly over"
            time.sleep(0.05)
        assert taken == [JOB]
        assert queue.get_job(JOB, tiles=False).state == "done"
        assert storage.image_path(JOB).is_file()
    finally:
        assembler.close()
        queue.r.close()


class ConnectionLostOncePerJob(Queue):
    """The queue whose first read of each job meets the connection closed by the server."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.lost: set[str] = set()

    def get_job(self, job_id, *args, **kw):
        if job_id not in self.lost:
            self.lost.add(job_id)
            raise redis.ConnectionError("Connection closed by server.")
        return super().get_job(job_id, *args, **kw)


def test_interrupted_assemblies_of_jobs_another_api_assembled_and_deleted_are_forgotten(redis_server, tmp_path):
    """API instance A's assembly of each job is cut short by Redis (A counts the interruption); B's recovery
    assembles the job and the job is deleted (the DELETE route: the queue, storage, B's forget). A kept a
    count per such job for ever: its dict grew by one per deleted job. Its recovery loop now drops them."""
    scene = tiny_scene(width=16, height=16, tile=16, spp=1)
    fields = {"name": "t", "scene_sha256": "x", "width": 16, "height": 16, "spp": 1, "tile_size": 16}
    storage = Storage(tmp_path / "store")
    storage.ensure()
    queue_a = ConnectionLostOncePerJob(connect(redis_server.url), lease_seconds=0.3)
    queue_b = Queue(connect(redis_server.url), lease_seconds=0.3)
    a, b = Assembler(queue_a, storage, Settings()), Assembler(queue_b, storage, Settings())
    jobs = [f"outage1000{n:02d}" for n in range(3)]
    try:
        for jid in jobs:
            storage.put_scene(jid, json.dumps(scene))
            stored_tile(storage, scene, 0, jid)
            queue_b.submit(jid, priority=50, tiles=1, fields=fields)
            task, _ = queue_b.claim("w1")
            assert queue_b.complete(jid, 0, task.fence, "w1", 0.1)[0] == "finalize"
            a._finalize_logged(jid)  # interrupted: A counts it, the job stays assembling
            assert jid in a._interrupted and queue_b.get_job(jid, tiles=False).state == "assembling"
            deadline = time.monotonic() + 30
            while not b.recover():  # B takes the assembly over once A's guard lapses
                assert time.monotonic() < deadline, "the recovery never took the assembly over"
                time.sleep(0.05)
            assert queue_b.get_job(jid, tiles=False).state == "done"
            assert queue_b.delete(jid) == "ok"
            storage.delete_job(jid)
            b.forget(jid)
        assert sorted(a._interrupted) == jobs, "the fault was met for every job: the test proves something"
        a.recover()  # its recovery loop's next round
        assert a._interrupted == {}, a._interrupted
        # and on the instance that deletes: its forget drops the count at once
        a._interrupted["outage100099"] = 1
        a.forget("outage100099")
        assert a._interrupted == {}
    finally:
        a.close()
        b.close()
        queue_a.r.close()
        queue_b.r.close()
