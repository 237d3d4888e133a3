"""A job through the real farm (Redis, uvicorn, worker processes) gives the in-process image."""

from __future__ import annotations

import time

import pytest
from farm_fixtures import assert_same_image, render_in_process, shared_farm, slow_spp, tiny_scene  # noqa: F401


def test_job_through_the_farm_equals_the_in_process_render(shared_farm, tmp_path):
    scene = tiny_scene(width=48, height=32, spp=8, seed=7)
    res = shared_farm.client.submit(scene, priority=60)
    assert res["created"] and res["tiles"] == 6
    job = shared_farm.wait_job(res["id"])
    assert job["state"] == "done", job
    assert job["counts"]["done"] == 6 and all(t["state"] == "done" for t in job["tiles"])
    assert all(t["worker"] and t["attempts"] == 1 and t["seconds"] > 0 for t in job["tiles"])
    assert job["running_at"] <= job["assembling_at"] <= job["done_at"]
    out = tmp_path / "farm.exr"
    shared_farm.client.fetch_image(res["id"], out)
    assert_same_image(out, render_in_process(scene))


def test_events_preview_and_one_scene_build_per_job_per_worker(shared_farm):
    # 8 tiles of ~0.3 s each on 2 workers: the job is still rendering when the first ones finish.
    scene = tiny_scene(width=64, height=32, spp=slow_spp(0.3), seed=2)
    jid = shared_farm.client.submit(scene)["id"]
    kinds, progress, preview_seen = [], [], False
    for kind, data in shared_farm.client.events(jid):
        kinds.append(kind)
        if kind == "progress":
            progress.append(data["done"])
            if 1 <= data["done"] < 8 and not preview_seen:
                # The live preview shows the finished tiles while the rest render.
                png = shared_farm.client.http.get(f"/v1/jobs/{jid}/preview.png")
                assert png.status_code == 200 and png.content.startswith(b"\x89PNG")
                preview_seen = True
    assert kinds[0] == "snapshot" and kinds[-1] == "state"
    assert "tile" in kinds and preview_seen
    assert progress == sorted(progress) and progress[-1] == 8
    job = shared_farm.client.job(jid)
    assert job["state"] == "done" and job["stage"] == "tiles"
    used = {t["worker"] for t in job["tiles"]}
    assert len(used) == 2, "two idle workers share one frame"
    # Each worker announced its scene preparation, step by step, before its first tile was done
    # (the whole history: the first steps may come before the stream above connected).
    preparing: dict[str, list] = {}  # worker -> the preparation steps it reported, in order
    history = []
    for kind, data in shared_farm.client.events(jid, after="0-0"):
        history.append((kind, data))
        if kind == "preparing":
            preparing.setdefault(data["worker"], []).append((data["step"], data["steps"], data["phase"]))
    assert set(preparing) == used
    for steps in preparing.values():
        assert steps == [(0, 3, "scene"), (1, 3, "bvh"), (2, 3, "programs")]
    first_done = next(i for i, (k, d) in enumerate(history) if k == "tile" and d.get("state") == "done")
    assert [k for k, _ in history].index("preparing") < first_done
    tile = shared_farm.client.http.get(f"/v1/jobs/{jid}/tiles/3.exr")
    assert tile.status_code == 200 and tile.content[:4] == b"v/1\x01"
    png = shared_farm.client.http.get(f"/v1/jobs/{jid}/preview.png")
    assert png.status_code == 200 and png.content.startswith(b"\x89PNG")
    metrics = shared_farm.client.http.get("/metrics").text
    assert 'clfarm_jobs{state="done"}' in metrics and "clfarm_workers_alive 2.0" in metrics


def test_scene_is_built_once_per_job_per_worker(shared_farm):
    time.sleep(1.0)  # heartbeats carry the builds of the previous tests' jobs
    before = {w["id"]: w["scenes_built"] for w in shared_farm.client.workers()}
    jid = shared_farm.client.submit(tiny_scene(width=64, height=64, spp=4, seed=3))["id"]
    job = shared_farm.wait_job(jid)
    assert job["state"] == "done" and job["counts"]["total"] == 16
    time.sleep(1.0)  # the next heartbeat carries the count
    after = {w["id"]: w["scenes_built"] for w in shared_farm.client.workers()}
    rendered_by = {t["worker"] for t in job["tiles"]}
    for wid in rendered_by:
        assert after[wid] - before.get(wid, 0) == 1, "16 tiles, one scene build per worker"


def test_higher_priority_jobs_render_first(shared_farm):
    # the low job long enough (~1 s of tiles) that a worker's priority checks (every 0.1 s while it holds
    # tiles claimed together) come while it holds some: at 64 spp a fast farm finished it in one claimed batch
    low = shared_farm.client.submit(tiny_scene(width=64, height=64, spp=512, seed=4), priority=10)["id"]
    high = shared_farm.client.submit(tiny_scene(spp=64, seed=5), priority=90)["id"]
    a, b = shared_farm.wait_job(low), shared_farm.wait_job(high)
    assert a["state"] == b["state"] == "done"
    assert b["done_at"] < a["done_at"], "the high-priority job jumped the queue"
    # most of the low job was still to render when the high one began: it did not wait for it (started_at is a
    # claim's time: one worker may claim all 16 low tiles together while the other takes the high job at once)
    first_high = min(t["started_at"] for t in b["tiles"])
    assert sum(t["finished_at"] > first_high for t in a["tiles"]) >= 8, "the high job began after most of the low job"


def test_an_adaptive_job_through_the_farm_equals_the_in_process_render(shared_farm, tmp_path):
    """Adaptive sampling (worker/adaptive_sampling.py) makes the same stopping decisions on any worker."""
    from service.imaging.exr import read_exr

    scene = tiny_scene(width=32, height=32, tile=16, spp=256, seed=8)
    scene["integrator"].update(noise_threshold=0.1, min_spp=8)
    jid = shared_farm.client.submit(scene)["id"]
    assert shared_farm.wait_job(jid)["state"] == "done"
    shared_farm.client.fetch_image(jid, tmp_path / "a.exr")
    reference = render_in_process(scene)
    assert_same_image(tmp_path / "a.exr", reference)
    channels, attrs = read_exr(tmp_path / "a.exr")
    assert (channels["spp"] == reference.spp).all() and reference.spp.min() < reference.spp.max()
    assert attrs["clfarm:noise_threshold"] == pytest.approx(0.1)
