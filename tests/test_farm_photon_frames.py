"""A sequence of a photon-mapping scene on the farm: every frame traces its own photon passes (photon
task (frame index × passes + pass) × photon_tasks + chunk: service/protocol/photons.py), each frame's
gather tiles gather from that frame's maps, and each frame is assembled with its own. A point light
that moves between the two frames makes the frames differ; each equals the in-process render of that
frame alone (`scene_at`: its lights, its seed). A worker killed with -9 mid photon task loses nothing."""

from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest
from farm_fixtures import assert_same_image, exr_channels, farm_factory, redis_server, shared_farm, tiny_scene  # noqa: F401
from inprocess_cli import clfarm_in_process
from live_workers import heartbeating
from test_farm_photon import FAULTY_ENV, wait_photon_task

from service.protocol.frames import frame_infos
from service.protocol.photons import PHOTON_DTYPE, photons_from_bytes
from service.protocol.queue import Queue, Stage, connect
from service.scene import validate_scene
from service.scene.timeline import scene_at
from worker.render import SceneRenderer, render_frame


def moving_light_photon_sequence() -> dict:
    """24x24 (4 tiles of 16 a frame), frames 1-2, 1 pass of 2 photon tasks, a point light sliding across."""
    d = tiny_scene(width=24, height=24, tile=16, name="photon-frames")
    d["integrator"] = {
        "type": "photon",
        "spp": 2,
        "photons": 3000,
        "photon_tasks": 2,
        "passes": 1,
        "max_depth": 3,
        "radius": 0.2,
        "seed": 5,
        "direct_lighting": "photons",
    }
    d["lights"].append({"type": "point", "position": [-1.2, 1.8, 1.0], "intensity": [6.0, 5.0, 4.0]})
    track = {"target": "lights[1].position", "keys": [{"frame": 1, "value": [-1.2, 1.8, 1.0]}, {"frame": 2, "value": [1.2, 1.8, 1.0]}]}
    d["animation"] = {"start": 1, "end": 2, "tracks": [track]}
    return d


@pytest.fixture(scope="module")
def references():
    """Each frame rendered alone in this process (the still of that frame)."""
    d = moving_light_photon_sequence()
    scene = validate_scene(d)
    return d, {k: render_frame(scene_at(scene, k))[0] for k in (1, 2)}


def rgba_of(path) -> np.ndarray:
    ch = exr_channels(path)
    return np.stack([ch["R"], ch["G"], ch["B"], ch["A"]], axis=-1)


def test_a_photon_sequence_renders_each_frame_with_its_own_photon_map(shared_farm, references, tmp_path):  # noqa: F811
    d, ref = references
    client = shared_farm.client
    res = client.submit(d)
    assert res["created"] and res["tiles"] == 8 and res["photon_tasks"] == 4, res  # 2 frames x 1 pass x 2 tasks
    jid = res["id"]
    job = shared_farm.wait_job(jid)
    assert job["state"] == "done", job
    assert job["stage"] == "gather" and job["photon_counts"]["done"] == 4 and job["frames_done"] == 2
    tasks = job["photon_tasks"]
    assert [(t["frame_index"], t["pass_index"], t["chunk"]) for t in tasks] == [(0, 0, 0), (0, 0, 1), (1, 0, 0), (1, 0, 1)]
    for i in (0, 1):  # each frame's gathers wait on that frame's photons (not on the other frame's)
        frame_tasks = [t for t in tasks if t["frame_index"] == i]
        assert min(t["started_at"] for t in job["tiles"][4 * i : 4 * i + 4]) >= max(t["finished_at"] for t in frame_tasks)
    assert job["frames_gathering"] == 2
    # Each frame's map is stored apart and is that frame's photons (the frame's light, the frame's seed).
    names = sorted(p.name for p in (shared_farm.data / "jobs" / jid / "photons").iterdir())
    assert names == ["0-0.npy", "0-1.npy", "0.npy", "f1-0-0.npy", "f1-0-1.npy", "f1-0.npy"]
    scene = validate_scene(d)
    maps = []
    for i, k in enumerate((1, 2)):
        r = client.http.get(f"/v1/jobs/{jid}/photons/0.npy", params={"frame_index": i})
        assert r.status_code == 200, r.text
        served, expected = photons_from_bytes(r.content), SceneRenderer(scene_at(scene, k)).trace_pass(0)
        for field in PHOTON_DTYPE.names:
            np.testing.assert_array_equal(served[field], expected[field])
        maps.append(served)
    assert not np.array_equal(maps[0]["pos"][:100], maps[1]["pos"][:100]), "the light moved: the frames' photons differ"
    r = client.http.get(f"/v1/jobs/{jid}/photons/0.npy", params={"frame_index": 2})
    assert r.status_code == 404 and "frame_index" in r.text, r.text
    # Each frame is its in-process still; the two differ.
    for k in (1, 2):
        client.fetch_frame(jid, k, tmp_path / f"{k}.exr")
        assert_same_image(tmp_path / f"{k}.exr", ref[k])
    diff = np.abs(rgba_of(tmp_path / "1.exr")[..., :3] - rgba_of(tmp_path / "2.exr")[..., :3]).mean()
    assert diff > 0.01 * float(ref[1].rgba[..., :3].mean()), diff
    # The job's events: a frame's photon tasks, then its stage change to the gather, then its tiles.
    events = list(client.events(jid, after="0-0"))
    kinds = [k for k, _ in events]
    assert kinds.count("photon") == 8 and kinds.count("frame") >= 2 and kinds.count("stage") == 2
    assert_each_frame_gathers_after_its_photons(events)


def assert_each_frame_gathers_after_its_photons(events: list[tuple[str, dict]], tiles: int = 4, photon_tasks: int = 2) -> None:
    """In the job's event log: no tile of a frame is claimed before that frame's photon tasks are all
    done, and each frame's one `stage` event (to the gather) comes right when its last one is."""
    done = [0, 0]
    stages = []
    for k, e in events:
        if k == "photon" and e.get("state") == "done":
            done[e["task"] // photon_tasks] += 1
        elif k == "stage":
            assert e["stage"] == "gather" and done[e["index"]] == photon_tasks, (e, done)
            stages.append(e["index"])
        elif k == "tile" and e.get("state") == "rendering":
            assert done[e["tile"] // tiles] == photon_tasks, f"tile {e['tile']} claimed before its frame's photons: {done}"
    assert sorted(stages) == [0, 1], stages


def test_one_worker_gathers_frame_0_before_it_traces_frame_1s_photons(farm_factory, references, tmp_path):  # noqa: F811
    """Frame 0's tiles are claimable once frame 0's photons are done: a lone worker claims them before frame
    1's photon tasks are done (their queued entries went behind frame 0's tiles); the images are unchanged."""
    d, ref = references
    farm = farm_factory(workers=1)
    jid = farm.client.submit(d)["id"]
    job = farm.wait_job(jid)
    assert job["state"] == "done" and job["frames_gathering"] == 2, job
    events = list(farm.client.events(jid, after="0-0"))
    assert_each_frame_gathers_after_its_photons(events)
    order = [(k, e) for k, e in events if (k == "tile" and e.get("state") == "rendering") or (k == "photon" and e.get("state") == "done")]
    first_frame_0_claim = next(i for i, (k, e) in enumerate(order) if k == "tile" and e["tile"] < 4)
    frame_1_photons_done = max(i for i, (k, e) in enumerate(order) if k == "photon" and e["task"] >= 2)
    assert first_frame_0_claim < frame_1_photons_done, order
    # The task records say the same: a frame-0 tile started before frame 1's last photon task finished.
    frame_1_finished = max(t["finished_at"] for t in job["photon_tasks"] if t["frame_index"] == 1)
    assert min(t["started_at"] for t in job["tiles"][:4]) < frame_1_finished
    for k in (1, 2):
        farm.client.fetch_frame(jid, k, tmp_path / f"{k}.exr")
        assert_same_image(tmp_path / f"{k}.exr", ref[k])
    st = clfarm_in_process("status", jid, env={"CLFARM_URL": farm.url})
    assert st.exit_code == 0 and "frames: 2/2 gathering (their photons traced), 0 tracing photons" in st.stdout, st.stdout


def test_kill_9_mid_photon_task_of_a_sequence_loses_nothing(farm_factory, references, tmp_path):
    d, ref = references
    farm = farm_factory(workers=0, lease=1.5)
    farm.add_worker(module="faulty_worker", FAULTY_TILES="none", FAULTY_PHOTON_SLEEP="30", CLFARM_WORKER_ID="victim", **FAULTY_ENV)
    farm.wait_workers(1)
    jid = farm.client.submit(d)["id"]
    task = wait_photon_task(farm, jid, "victim")
    os.kill(farm.workers[0].pid, signal.SIGKILL)
    farm.workers[0].wait()
    farm.add_worker(CLFARM_WORKER_ID="healthy")
    job = farm.wait_job(jid, timeout=90)
    assert job["state"] == "done", job
    taken = job["photon_tasks"][task["index"]]
    assert taken["worker"] == "healthy" and taken["attempts"] == 2
    assert job["frames_gathering"] == 2  # the taken-over task counted once toward its frame's gate
    assert_each_frame_gathers_after_its_photons(list(farm.client.events(jid, after="0-0")))
    for k in (1, 2):
        farm.client.fetch_frame(jid, k, tmp_path / f"{k}.exr")
        assert_same_image(tmp_path / f"{k}.exr", ref[k])


def test_a_photon_sequences_tasks_count_its_photon_tasks_against_max_tasks():
    from service.scene import SceneError
    from service.scene.limits import Limits

    d = moving_light_photon_sequence()  # 2 frames x (4 tiles + 1 pass x 2 photon tasks) = 12 tasks
    validate_scene(d, Limits(max_tasks=12))
    with pytest.raises(SceneError) as e:
        validate_scene(d, Limits(max_tasks=11))
    assert e.value.messages == [
        "integrator.photon_tasks: 2 frame(s) × (4 tiles + 1 passes × 2 photon tasks) = 12 tasks exceed the limit max_tasks=11 "
        "(fewer photon tasks or passes, or fewer frames a job)"
    ]


# --- queue level: the per-frame gate against a real redis-server ---------------------------

# 2 frames of 2 tiles, 1 pass of 2 photon tasks a frame: photon tasks 0-1 are frame 0's, 2-3 frame 1's.
SEQ_FIELDS = {
    "name": "s",
    "scene_sha256": "x",
    "width": 32,
    "height": 16,
    "spp": 1,
    "tile_size": 16,
    "photon_chunks": 2,
    "photon_passes": 1,
    "frames": 2,
    "frame_start": 1,
    "frame_step": 1,
    "frame_tiles": 2,
}


@pytest.fixture
def queue(redis_server):  # noqa: F811
    q = Queue(connect(redis_server.url), lease_seconds=0.3, max_attempts=2, blocklist_failures=3)
    yield q
    q.r.close()


def sequence_job(q: Queue, jid: str) -> None:
    stages = [Stage("photon", 4, "photons"), Stage("tile", 4, "gather", after="photon")]
    q.submit(jid, priority=50, fields=SEQ_FIELDS, stages=stages)


def frame_states(q: Queue, jid: str) -> list[str]:
    return [f.state.value for f in frame_infos(q.get_job(jid), q.tiles_hash(jid), q.frame_marks(jid))]


def test_a_frames_tiles_are_claimed_once_its_own_photons_are_done(queue):
    sequence_job(queue, "seq00")
    assert frame_states(queue, "seq00") == ["photons", "photons"]
    done = []
    for n in (0, 1):
        t = queue.claim("w")[0]
        assert (t.kind, t.tile) == ("photon", n)
        done.append(queue.complete(t.job, t.tile, t.fence, "w", 0.1, kind="photon")[0])
        assert queue.complete(t.job, t.tile, t.fence, "w", 0.1, kind="photon")[0] == "duplicate"  # counted once
    job = queue.get_job("seq00")
    assert done == ["ok", "ok"] and job.frames_gathering == 1 and job.stage == "gather"
    assert job.counts.queued == 2 and job.counts.waiting == 2, "frame 0's tiles are queued, frame 1's wait"
    assert frame_states(queue, "seq00") == ["queued", "photons"]
    # Frame 1's photon tasks were queued first, and went behind frame 0's tiles when frame 0 opened.
    order = [(t.kind, t.tile) for t in (queue.claim("w")[0] for _ in range(4))]
    assert order == [("tile", 0), ("tile", 1), ("photon", 2), ("photon", 3)], order
    assert queue.claim("w")[0] is None, "frame 1's tiles wait for its photons"
    stages = [json.loads(f["data"]) for _, f in queue.r.xrange("clfarm:job:seq00:events") if f["type"] == "stage"]
    assert [(e["stage"], e["index"], e["frame"], e["tasks"]) for e in stages] == [("gather", 0, 1, 2)]


def test_the_frame_gate_survives_takeovers_failures_and_retry(queue):
    queue.heartbeat("w-old", {"host": "test"})
    sequence_job(queue, "seq01")
    old = queue.claim("w-old")[0]
    assert (old.kind, old.tile) == ("photon", 0)
    with heartbeating(queue, "w-new"):
        time.sleep(0.4)  # w-old goes silent: its photon task is taken over (a re-lease)
        new = queue.claim("w-new")[0]
        assert (new.kind, new.tile, new.attempt) == ("photon", 0, 2)
        assert queue.complete("seq01", 0, old.fence, "w-old", 1.0, kind="photon")[0] == "stale"
        assert queue.complete("seq01", 0, new.fence, "w-new", 1.0, kind="photon")[0] == "ok"
        assert queue.get_job("seq01").frames_gathering == 0, "one of frame 0's two photon tasks is done"
        p1 = queue.claim("w-new")[0]
        assert queue.complete("seq01", p1.tile, p1.fence, "w-new", 1.0, kind="photon")[0] == "ok"
        tile = queue.claim("w-new")[0]
        assert (tile.kind, tile.tile) == ("tile", 0)
        assert queue.complete("seq01", 0, tile.fence, "w-new", 1.0)[0] == "ok"
        # Frame 1's photon task 2 fails on each attempt: the job fails, both frames' unfinished tiles end with it.
        held = [queue.claim("w-new")[0] for _ in range(2)]
        assert [(t.kind, t.tile) for t in held] == [("tile", 1), ("photon", 2)]
        assert queue.fail("w-new", held[1], "kernel crash", []) == "requeued"  # (behind photon task 3)
        retried = [queue.claim("w-new")[0] for _ in range(2)]
        assert [(t.kind, t.tile, t.attempt) for t in retried] == [("photon", 3, 1), ("photon", 2, 2)]
        assert queue.fail("w-new", retried[1], "kernel crash", []) == "failed"
    job = queue.get_job("seq01")
    assert job.state == "failed" and job.error.startswith("photon task 2 failed after 2 attempts"), job.error
    assert [t.state.value for t in job.tiles] == ["done", "cancelled", "cancelled", "cancelled"]
    # Retry: frame 0's photons are done, so its tile is queued at once; frame 1's wait for photon task 2.
    assert queue.retry("seq01")[0] == "ok"
    job = queue.get_job("seq01")
    assert [t.state.value for t in job.tiles] == ["done", "queued", "waiting", "waiting"] and job.frames_gathering == 1
    assert frame_states(queue, "seq01") == ["rendering", "photons"]  # (frame 0: one tile done)
    order = [(t.kind, t.tile) for t in (queue.claim("w-new")[0] for _ in range(3))]
    assert order == [("tile", 1), ("photon", 2), ("photon", 3)], "frame 0's tile before frame 1's photons"


def test_retry_frame_of_a_frame_whose_photons_failed_traces_them_first(queue):
    queue.heartbeat("w", {"host": "test"})
    sequence_job(queue, "seq02")
    for kind, n in [("photon", 0), ("photon", 1), ("tile", 0), ("tile", 1)]:  # frame 0 (frame 1's photons went behind)
        t = queue.claim("w")[0]
        assert (t.kind, t.tile) == (kind, n)
        queue.complete("seq02", n, t.fence, "w", 0.1, kind=kind)
    p2 = queue.claim("w")[0]
    assert (p2.kind, p2.tile) == ("photon", 2) and queue.fail("w", p2, "crash", []) == "requeued"
    p3, p2 = queue.claim("w")[0], queue.claim("w")[0]
    assert (p3.tile, p2.tile) == (3, 2) and queue.fail("w", p2, "crash", []) == "failed"
    assert queue.get_job("seq02").state == "failed"
    assert queue.retry_frame("seq02", 1)[0] == "ok"
    job = queue.get_job("seq02")
    assert job.state == "queued" and [t.state.value for t in job.tiles[2:]] == ["waiting", "waiting"]
    assert [t.state.value for t in job.photon_tasks[2:]] == ["queued", "queued"]
    for n in (2, 3):
        t = queue.claim("w")[0]
        assert (t.kind, t.tile) == ("photon", n), "the frame's tiles wait for its photons"
        queue.complete("seq02", n, t.fence, "w", 0.1, kind="photon")
        assert queue.get_job("seq02").state == "running", "the job is not back to failed while the frame's tiles wait"
    outcomes = []
    for m in (2, 3):
        t = queue.claim("w")[0]
        assert (t.kind, t.tile) == ("tile", m)
        outcomes.append(queue.complete("seq02", m, t.fence, "w", 0.1)[0])
    assert outcomes == ["ok", "finalize"], "every task done: the job assembles"


def test_a_job_whose_photons_were_not_counted_per_frame_opens_at_the_last(queue):
    """A job submitted before the per-frame gate (its first photon task done then, uncounted) is not
    stranded: the last photon task's completion opens every tile still waiting (the per-kind gate)."""
    sequence_job(queue, "seq03")
    tasks = [queue.claim("w")[0] for _ in range(4)]
    queue.complete("seq03", 0, tasks[0].fence, "w", 0.1, kind="photon")
    queue.r.hdel("clfarm:job:seq03:frames", "pd:0")  # as if done before the gate existed
    for t in tasks[1:]:
        queue.complete("seq03", t.tile, t.fence, "w", 0.1, kind="photon")
    job = queue.get_job("seq03")
    assert job.counts.queued == 4 and job.counts.waiting == 0 and job.stage == "gather"
    assert sorted(t.tile for t in (queue.claim("w")[0] for _ in range(4))) == [0, 1, 2, 3]
