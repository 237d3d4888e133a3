"""Photon mapping through the farm: photon tasks, task dependencies, the stored photon map.

Queue level (real redis-server): gather tiles wait until every photon task is
done, then are queued in the completion that finishes the photon pass; photon
tasks take leases, fencing, retries, blocklisting, cancel and priorities as
tiles do. Farm level (real redis-server, uvicorn and worker processes, real
kernels): a photon job renders to the same EXR as the in-process render, its
photon map is served once per pass, uploads are validated, and a worker
killed with -9 mid photon task is taken over.
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from farm_fixtures import (  # noqa: F401
    REPO,
    TESTS,
    assert_same_image,
    farm_factory,
    redis_server,
    render_in_process,
    shared_farm,
    tiny_scene,
)
from live_workers import heartbeating

from service.protocol.photons import PHOTON_DTYPE, photons_from_bytes, photons_to_bytes
from service.protocol.queue import Queue, Stage, Task, connect

FAULTY_ENV = {"PYTHONPATH": f"{TESTS}{os.pathsep}{REPO}"}

FIELDS = {"name": "t", "scene_sha256": "x", "width": 32, "height": 32, "spp": 1, "tile_size": 16}


def alive(q: Queue, *workers: str) -> None:
    for w in workers:
        q.heartbeat(w, {"host": "test"})


# --- queue level: the dependency mechanism against a real redis-server --------------------

PHOTON_FIELDS = {"name": "p", "scene_sha256": "x", "width": 32, "height": 32, "spp": 1, "tile_size": 16, "photon_chunks": 2}


@pytest.fixture
def queue(redis_server):
    q = Queue(connect(redis_server.url), lease_seconds=0.3, max_attempts=2, blocklist_failures=3)
    yield q
    q.r.close()


def photon_job(q: Queue, jid: str, photon_tasks: int = 4, tiles: int = 3, priority: int = 50) -> None:
    stages = [Stage("photon", photon_tasks, "photons"), Stage("tile", tiles, "gather", after="photon")]
    q.submit(jid, priority=priority, fields=PHOTON_FIELDS, stages=stages)


def drain(q: Queue, worker: str = "w") -> list[Task]:
    out = []
    while (t := q.claim(worker)[0]) is not None:
        out.append(t)
    return out


def test_gather_tiles_wait_until_every_photon_task_is_done(queue):
    photon_job(queue, "phot00")
    job = queue.get_job("phot00")
    assert job.stage == "photons"
    assert job.counts.waiting == 3 and job.counts.queued == 0
    assert job.photon_counts.total == 4 and job.photon_counts.queued == 4
    assert [(t.pass_index, t.chunk) for t in job.photon_tasks] == [(0, 0), (0, 1), (1, 0), (1, 1)]
    assert queue.stats()["queue_depth"] == 4, "only the photon tasks are in the streams"
    first = drain(queue)
    assert [(t.kind, t.tile) for t in first] == [("photon", n) for n in range(4)], "tiles are not claimable yet"
    for t in first[:3]:
        assert queue.complete(t.job, t.tile, t.fence, "w", 0.1, kind="photon")[0] == "ok"
        # A duplicate completion (at-least-once delivery) must not count twice.
        assert queue.complete(t.job, t.tile, t.fence, "w", 0.1, kind="photon")[0] == "duplicate"
    assert queue.claim("w")[0] is None and queue.get_job("phot00").counts.waiting == 3
    last = first[3]
    assert queue.complete(last.job, last.tile, last.fence, "w", 0.1, kind="photon") == ("ok", 4, 4)
    job = queue.get_job("phot00")
    assert job.stage == "gather" and job.counts.queued == 3 and job.counts.waiting == 0
    assert job.photon_counts.done == 4 and all(t.state == "done" and t.worker == "w" for t in job.photon_tasks)
    tiles = drain(queue)
    assert [(t.kind, t.tile) for t in tiles] == [("tile", 0), ("tile", 1), ("tile", 2)]
    outcomes = [queue.complete(t.job, t.tile, t.fence, "w", 0.1)[0] for t in tiles]
    assert outcomes == ["ok", "ok", "finalize"], "the job finalizes once every kind is done"
    kinds = [json.loads(f["data"]).get("stage") for _, f in queue.r.xrange("clfarm:job:phot00:events") if f["type"] == "stage"]
    assert kinds == ["gather"]


def test_photon_tasks_take_leases_fences_retries_and_failures_like_tiles(queue):
    alive(queue, "w-old", "w-new")
    photon_job(queue, "phot01", photon_tasks=2, tiles=1)
    old = queue.claim("w-old")[0]
    assert old.kind == "photon" and old.name == "photon task 0"
    with heartbeating(queue, "w-new"):
        time.sleep(0.4)  # w-old goes silent (w-new lives on): its photon task is taken over
        new = queue.claim("w-new")[0]
    assert (new.kind, new.tile, new.attempt) == ("photon", 0, 2) and new.fence != old.fence
    assert queue.renew("w-old", old) == "lost"
    assert queue.complete("phot01", 0, old.fence, "w-old", 1.0, kind="photon")[0] == "stale"
    assert queue.fail("w-old", old, "late", []) == "stale"
    assert queue.complete("phot01", 0, new.fence, "w-new", 1.0, kind="photon")[0] == "ok"
    other = queue.claim("w-new")[0]
    assert other.kind == "photon" and other.tile == 1
    assert queue.fail("w-new", other, "kernel crash", ["last words"]) == "requeued"
    again = queue.claim("w-old")[0]
    assert (again.kind, again.tile, again.attempt) == ("photon", 1, 2)
    assert queue.fail("w-old", again, "kernel crash again", []) == "failed"
    job = queue.get_job("phot01")
    assert job.state == "failed" and job.error.startswith("photon task 1 failed after 2 attempts")
    assert job.photon_tasks[1].state == "failed" and job.tiles[0].state == "cancelled", "the waiting tile ends with the job"
    assert any("[w-new photon task 1] last words" in line for line in job.log)
    # Retry: the done photon task stays done; the failed one is queued; the tile waits again.
    assert queue.retry("phot01") == ("ok", 1)
    job = queue.get_job("phot01")
    assert job.photon_counts.queued == 1 and job.photon_counts.done == 1 and job.counts.waiting == 1
    t = queue.claim("w-new")[0]
    assert (t.kind, t.tile, t.attempt) == ("photon", 1, 1)
    assert queue.complete("phot01", 1, t.fence, "w-new", 0.1, kind="photon")[0] == "ok"
    tile = queue.claim("w-new")[0]
    assert tile.kind == "tile" and queue.complete("phot01", 0, tile.fence, "w-new", 0.1)[0] == "finalize"


def test_cancel_during_the_photon_pass_and_priorities_across_kinds(queue):
    photon_job(queue, "phot02", photon_tasks=3, tiles=2, priority=20)
    queue.submit("path00", priority=80, tiles=1, fields=FIELDS)
    t = queue.claim("w")[0]
    assert (t.job, t.kind) == ("path00", "tile"), "priorities hold across task kinds"
    p = queue.claim("w")[0]
    assert (p.job, p.kind) == ("phot02", "photon")
    assert queue.cancel("phot02") == "ok"
    assert queue.renew("w", p) == "cancelled"
    assert queue.complete("phot02", p.tile, p.fence, "w", 0.1, kind="photon")[0] == "gone"
    assert queue.release("w", p) == "dropped"
    job = queue.get_job("phot02")
    assert job.state == "cancelled" and job.counts.cancelled == 2 and job.photon_counts.cancelled == 3
    assert queue.claim("w")[0] is None and queue.stats()["queue_depth"] == 0


def test_a_worker_failing_photon_tasks_is_blocklisted(queue):
    alive(queue, "bad", "good")
    queue.max_attempts = 5
    photon_job(queue, "phot03", photon_tasks=4, tiles=1)
    for _ in range(3):
        t = queue.claim("bad")[0]
        assert t.kind == "photon" and queue.fail("bad", t, "driver crash", []) == "requeued"
    assert queue.get_job("phot03").blocklist == ["bad"]
    assert queue.claim("bad")[0] is None, "a blocklisted worker gets no task of the job"
    while (t := queue.claim("good")[0]) is not None:
        queue.complete(t.job, t.tile, t.fence, "good", 0.1, kind=t.kind)
    job = queue.get_job("phot03")
    assert job.state == "assembling" and all(t.worker == "good" for t in job.photon_tasks + job.tiles)


# --- farm level: real redis-server, uvicorn, worker processes and kernels ---------------------


def photon_scene(**integ) -> dict:
    """32x32 (4 tiles), 2 passes of 3 photon tasks: a few hundred ms of kernels in all."""
    d = tiny_scene(width=32, height=32, tile=16, name="photon")
    d["integrator"] = {
        "type": "photon",
        "spp": 4,
        "photons": 6000,
        "photon_tasks": 3,
        "passes": 2,
        "max_depth": 4,
        "radius": 0.15,
        "seed": 3,
        "direct_lighting": "photons",
        **integ,
    }
    return d


@pytest.fixture(scope="module")
def photon_reference():
    scene = photon_scene()
    return scene, render_in_process(scene)


def test_the_photon_wire_format_is_the_workers():
    from worker import photon_map

    assert photon_map.PHOTON_DTYPE == PHOTON_DTYPE
    a = np.zeros(3, PHOTON_DTYPE)
    a["pos"] = [[1, 2, 3], [4, 5, 6], [7, 8, 9]]
    assert photons_to_bytes(a) == photon_map.photons_to_bytes(a)
    np.testing.assert_array_equal(photons_from_bytes(photon_map.photons_to_bytes(a)), a)


def test_a_photon_job_through_the_farm_equals_the_in_process_render(shared_farm, photon_reference, tmp_path):
    scene, reference = photon_reference
    client = shared_farm.client
    res = client.submit(scene)
    assert res["created"] and res["tiles"] == 4 and res["photon_tasks"] == 6
    jid = res["id"]
    job = shared_farm.wait_job(jid)
    assert job["state"] == "done", job
    assert job["stage"] == "gather" and job["counts"]["done"] == 4 and job["photon_counts"]["done"] == 6
    tasks = job["photon_tasks"]
    assert [(t["pass_index"], t["chunk"]) for t in tasks] == [(p, c) for p in range(2) for c in range(3)]
    assert all(t["state"] == "done" and t["worker"] and t["attempts"] == 1 and t["seconds"] > 0 for t in tasks)
    # The dependency held: no tile started before the last photon task was done.
    last_photon = max(t["finished_at"] for t in tasks)
    assert min(t["started_at"] for t in job["tiles"]) >= last_photon
    # The job's whole event history: photon tasks, then the stage change, then the tiles.
    history = [(k, d) for k, d in client.events(jid, after="0-0")]
    kinds = [k for k, _ in history]
    assert kinds.count("photon") == 12, "each photon task: rendering, done"
    stage_at = kinds.index("stage")
    assert history[stage_at][1] == {"stage": "gather", "kind": "tile", "tasks": 4}
    assert max(i for i, k in enumerate(kinds) if k == "photon") < stage_at < kinds.index("tile")
    # The gather workers fetched each pass's map from the API, which stored it once.
    photons_dir = shared_farm.data / "jobs" / jid / "photons"
    assert sorted(p.name for p in photons_dir.iterdir()) == [
        "0-0.npy",
        "0-1.npy",
        "0-2.npy",
        "0.npy",
        "1-0.npy",
        "1-1.npy",
        "1-2.npy",
        "1.npy",
    ]
    from service.scene import validate_scene
    from worker.render import SceneRenderer

    local = SceneRenderer(validate_scene(scene))
    for p in range(2):
        client.fetch_photons(jid, p, tmp_path / f"{p}.npy")
        served = photons_from_bytes((tmp_path / f"{p}.npy").read_bytes())
        expected = local.trace_pass(p)
        assert len(served) > 1000
        for field in PHOTON_DTYPE.names:
            np.testing.assert_array_equal(served[field], expected[field])
    client.fetch_image(jid, tmp_path / "farm.exr")
    assert_same_image(tmp_path / "farm.exr", reference)
    # clfarm status shows the photon pass.
    env = {**os.environ, "CLFARM_URL": shared_farm.url, "PYTHONPATH": str(REPO)}
    st = subprocess.run([sys.executable, "-m", "service.cli", "status", jid], env=env, capture_output=True, text=True)
    assert st.returncode == 0, st.stderr
    assert "stage gather" in st.stdout and "tiles 4/4 done" in st.stdout and "photon tasks 6/6 done" in st.stdout


def test_photon_uploads_are_fenced_validated_and_served_once_per_pass(farm_factory):
    farm = farm_factory(workers=0, max_upload_bytes=1 << 20)
    http = farm.client.http
    scene = photon_scene(photons=200, photon_tasks=2, passes=1)  # 100 photons per task, max_depth 4
    jid = farm.client.submit(scene)["id"]
    job = farm.client.job(jid)
    assert job["stage"] == "photons" and job["counts"]["waiting"] == 4 and job["photon_counts"]["queued"] == 2
    assert [t["state"] for t in job["tiles"]] == ["waiting"] * 4
    r = http.get(f"/v1/jobs/{jid}/photons/0.npy")
    assert r.status_code == 409 and "0 of 2 photon tasks done" in r.json()["detail"]
    assert http.get(f"/v1/jobs/{jid}/photons/1.npy").status_code == 404, "one pass only"
    q = Queue(connect(farm.redis_url))
    try:
        t0, t1 = q.claim("w-test")[0], q.claim("w-test")[0]
    finally:
        q.r.close()
    assert (t0.kind, t0.tile, t1.kind, t1.tile) == ("photon", 0, "photon", 1)

    def put(chunk, body, fence=None):
        fence = fence or (t0 if chunk == 0 else t1).fence
        return http.put(
            f"/v1/jobs/{jid}/photons/0/{chunk}.npy",
            params={"fence": fence, "worker": "w-test", "seconds": 0.5},
            content=body,
            headers={"content-type": "application/octet-stream"},
        )

    def photons(n, seed):
        a = np.zeros(n, PHOTON_DTYPE)
        rng = np.random.default_rng(seed)
        for f in ("pos", "dir", "power"):
            a[f] = rng.random((n, 3), dtype=np.float32)
        a["normal"] = rng.integers(0, 2**32, n, dtype=np.uint32)
        return a

    def status(r):
        return r.status_code, r.json()["detail"]

    buf = io.BytesIO()
    np.save(buf, np.zeros((10, 3), np.float32))
    assert status(put(0, b"junk"))[0] == 422 and "not a .npy file" in status(put(0, b"junk"))[1]
    code, detail = status(put(0, buf.getvalue()))
    assert code == 422 and "wrong dtype or shape" in detail
    code, detail = status(put(0, photons_to_bytes(photons(401, 1))))
    assert code == 422 and "at most 400" in detail
    assert put(0, photons_to_bytes(photons(2000, 1))).status_code == 413, "larger than such a task can produce"
    bad = photons(10, 1)
    bad["power"][3] = np.nan
    code, detail = status(put(0, photons_to_bytes(bad)))
    assert code == 422 and "finite" in detail
    code, detail = status(put(0, photons_to_bytes(photons(10, 1)), fence=f"{int(t0.fence, 16) ^ 7:016x}"))
    assert code == 409 and "stale" in detail
    assert http.put(f"/v1/jobs/{jid}/photons/0/2.npy", params={"fence": 1, "worker": "w"}, content=b"x").status_code == 404
    # Chunk 1 lands first; the pass's map is still in chunk order.
    a, b = photons(60, 2), photons(40, 3)
    assert put(1, photons_to_bytes(b)).json() == {"status": "ok", "done": 1, "total": 2}
    assert http.get(f"/v1/jobs/{jid}/photons/0.npy").status_code == 409
    assert put(0, photons_to_bytes(a)).json() == {"status": "ok", "done": 2, "total": 2}
    assert put(0, photons_to_bytes(a)).json()["status"] == "duplicate", "at-least-once: a second upload is harmless"
    job = farm.client.job(jid)
    assert job["stage"] == "gather" and job["counts"]["queued"] == 4 and job["counts"]["waiting"] == 0
    assert job["photon_tasks"][0]["seconds"] == 0.5 and job["photon_tasks"][1]["worker"] == "w-test"
    r = http.get(f"/v1/jobs/{jid}/photons/0.npy")
    assert r.status_code == 200
    served = photons_from_bytes(r.content)
    np.testing.assert_array_equal(served, np.concatenate([a, b]))
    assert http.get(f"/v1/jobs/{jid}/photons/0.npy").content == r.content
    path = farm.client.submit(tiny_scene())["id"]
    assert http.get(f"/v1/jobs/{path}/photons/0.npy").status_code == 404, "a path-traced job has no photon map"


def wait_photon_task(farm, job_id: str, worker: str, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for t in farm.client.job(job_id).get("photon_tasks") or []:
            if t["state"] == "rendering" and t["worker"] == worker:
                return t
        time.sleep(0.02)
    raise AssertionError(f"no photon task started on {worker}")


def test_kill_9_mid_photon_task_is_taken_over_and_the_image_is_still_right(farm_factory, photon_reference, tmp_path):
    scene, reference = photon_reference
    farm = farm_factory(workers=0, lease=1.5)
    farm.add_worker(module="faulty_worker", FAULTY_TILES="none", FAULTY_PHOTON_SLEEP="30", CLFARM_WORKER_ID="victim", **FAULTY_ENV)
    farm.wait_workers(1)
    jid = farm.client.submit(scene)["id"]
    task = wait_photon_task(farm, jid, "victim")
    # The workers list says what the victim is busy with (the dashboard's workers table shows it).
    deadline = time.monotonic() + 10
    while (info := next(w for w in farm.client.workers() if w["id"] == "victim"))["photon_task"] is None:
        assert time.monotonic() < deadline, info
        time.sleep(0.05)
    assert info["photon_task"] == task["index"] and info["tile"] is None and info["job"] == jid
    os.kill(farm.workers[0].pid, signal.SIGKILL)
    farm.workers[0].wait()
    farm.add_worker(CLFARM_WORKER_ID="healthy")
    job = farm.wait_job(jid, timeout=90)
    assert job["state"] == "done", job
    taken = job["photon_tasks"][task["index"]]
    assert taken["worker"] == "healthy" and taken["attempts"] == 2
    assert any(f"photon task {task['index']}: worker victim stopped renewing" in line for line in job["log"]), job["log"]
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", reference)


def test_a_failing_photon_task_fails_the_job_then_retry_completes_it(farm_factory, photon_reference, tmp_path):
    scene, reference = photon_reference
    farm = farm_factory(workers=0, lease=2.0)
    farm.add_worker(module="faulty_worker", FAULTY_TILES="none", FAULTY_PHOTONS="4", **FAULTY_ENV)
    farm.wait_workers(1)
    jid = farm.client.submit(scene)["id"]
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "failed"
    assert job["error"].startswith("photon task 4 failed after 3 attempts") and "injected fault in photon task 4" in job["error"]
    bad = job["photon_tasks"][4]
    assert bad["state"] == "failed" and bad["attempts"] == 3 and (bad["pass_index"], bad["chunk"]) == (1, 1)
    assert all(t["state"] == "cancelled" and t["worker"] is None for t in job["tiles"]), "no gather tile ever ran"
    assert any("about to fail photon task 4" in line for line in job["log"])
    farm.replace_first_worker()
    assert farm.client.retry(jid)["state"] == "queued"
    job = farm.wait_job(jid, timeout=60)
    assert job["state"] == "done" and job["error"] is None
    assert job["photon_tasks"][4]["attempts"] == 1 and job["photon_tasks"][0]["attempts"] == 1, "done tasks were kept"
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", reference)
