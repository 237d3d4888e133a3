"""A sequence through the farm: frames × tiles, each frame equal to the in-process still of scene_at(k).

Small on purpose: 32x24 or 16x16 films, 1-2 spp, a few frames (issue 14, "The farm").
"""

from __future__ import annotations

import os
import signal
import time

import httpx
import numpy as np
import pytest
from farm_fixtures import exr_channels, farm_factory, render_in_process, shared_farm, tiny_scene  # noqa: F401

from service.frame_ranges import FrameRange, FrameRangeError, apply_range, frame_name, parse_range, sequence_pattern
from service.imaging.preview import srgb_encode
from service.scene.frame_document import frame_document


def camera_sequence(width: int = 32, height: int = 24, tile: int = 16, spp: int = 2, frames: int = 3) -> dict:
    """tiny_scene with its camera and a material animated (the geometry stays put)."""
    scene = tiny_scene(width=width, height=height, tile=tile, spp=spp, seed=11, name="seq")
    scene["animation"] = {
        "start": 1,
        "end": frames,
        "tracks": [
            {"target": "camera.eye", "keys": [{"frame": 1, "value": [0, 1, 4]}, {"frame": max(2, frames), "value": [1.5, 1.2, 3.5]}]},
            {
                "target": "materials.red.reflectance",
                "keys": [{"frame": 1, "value": [0.7, 0.3, 0.2]}, {"frame": max(2, frames), "value": [0.2, 0.3, 0.7]}],
            },
        ],
    }
    return scene


def png_pixels(data: bytes, path) -> np.ndarray:
    """The (h, w, 3) uint8 pixels of PNG bytes (OpenImageIO reads files: written to ``path`` first)."""
    import OpenImageIO as oiio

    path.write_bytes(data)
    return oiio.ImageBuf(str(path)).get_pixels(oiio.UINT8)


def frame_rgba(path) -> np.ndarray:
    ch = exr_channels(path)
    return np.stack([ch["R"], ch["G"], ch["B"], ch["A"]], axis=-1)


def assert_frame_is_the_still(path, scene: dict, k: int) -> None:
    """The farm's frame k equals the in-process still render of scene_at(k) (up to float summation order)."""
    still = render_in_process(frame_document(scene, k))
    rgba = frame_rgba(path)
    assert float(still.rgba[..., :3].mean()) > 0.01, "a black reference proves nothing"
    np.testing.assert_allclose(rgba, still.rgba, rtol=1e-5, atol=1e-6, err_msg=f"frame {k}")
    np.testing.assert_allclose(exr_channels(path)["Z"], still.depth, rtol=1e-5, atol=1e-6)


# -- frame ranges and patterns (no farm) ---------------------------------------------------------------
def test_frame_ranges_parse_and_errors_name_the_option():
    assert parse_range("1-120x2") == FrameRange(1, 120, 2) and list(parse_range("1-9x4").frames()) == [1, 5, 9]
    assert parse_range("7") == FrameRange(7, 7, 1) and parse_range("-5--1") == FrameRange(-5, -1, 1)
    for bad, words in (
        ("abc", "not a frame range"),
        ("5-3", "ends (at 3) before it starts (at 5)"),
        ("1-9x0", "step 0"),
        ("", "not a frame"),
    ):
        with pytest.raises(FrameRangeError, match="--frames") as e:
            parse_range(bad)
        assert words in str(e.value)
    scene = camera_sequence(frames=10)
    narrowed = apply_range(scene, parse_range("2-9x3"))
    assert (narrowed["animation"]["start"], narrowed["animation"]["end"], narrowed["animation"]["step"]) == (2, 8, 3)
    assert scene["animation"]["end"] == 10, "the caller's document is not changed"
    with pytest.raises(FrameRangeError, match=r"--frames: 5-12 is outside the scene's animation frames 1-10"):
        apply_range(scene, parse_range("5-12"))
    with pytest.raises(FrameRangeError, match="no animation block"):
        apply_range(tiny_scene(), parse_range("1-3"))
    for bad in ("abc", None, [1], float("inf"), 1.5, True):  # (int() of them was a traceback, or 1.5 read as 1)
        broken = {**scene, "animation": {**scene["animation"], "end": bad}}
        with pytest.raises(FrameRangeError, match=r"--frames: the scene's animation.end is .*, not a frame number"):
            apply_range(broken, parse_range("1-3"))
    assert frame_name("out/shot.####.exr", 7) == "out/shot.0007.exr" and frame_name("a#b##", 3) == "a3b03"
    assert frame_name("s.###.exr", -7) == "s.-07.exr" and frame_name("s.#.exr", 1234) == "s.1234.exr"
    assert sequence_pattern("out/shot.exr") == "out/shot.####.exr"


def test_camera_only_frames_reuse_the_bvh_and_moving_geometry_refits_it():
    """The worker's per-frame renderers take the BVH from a cache keyed by geometry content; a frame
    whose shapes moved refits it (tests/test_bvh_refit.py tests the refit and its rebuilds)."""
    from service.scene import DEFAULT_LIMITS, validate_scene
    from worker.assets import AssetSource
    from worker.device import default_device
    from worker.frame_renderers import FrameRenderers
    from worker.scene_cache import GeometryCache

    device = default_device()
    cache: GeometryCache = GeometryCache(2)
    frames = FrameRenderers("job", validate_scene(camera_sequence(frames=4)), AssetSource(), device, cache, DEFAULT_LIMITS)
    built = [frames.renderer(k).bvh_built for k in frames.frames]
    assert built == [True, False, False, False] and cache.builds == 1
    moving = camera_sequence(frames=3)
    moving["animation"]["tracks"].append(
        {
            "target": "shapes[0].transform",
            "keys": [{"frame": 1, "value": {"translate": [0, 0, 0]}}, {"frame": 3, "value": {"translate": [0.4, 0, 0]}}],
        }
    )
    frames = FrameRenderers("job2", validate_scene(moving), AssetSource(), device, cache, DEFAULT_LIMITS)
    # Frame 1 has the sphere where the first scene had it: the same content, so that BVH is reused;
    # frames 2 and 3 moved it: the same primitives elsewhere, that tree refit.
    renderers = [frames.renderer(k) for k in frames.frames]
    assert [(r.bvh_built, r.bvh_refit) for r in renderers] == [(False, False), (False, True), (False, True)]
    assert (cache.builds, cache.refits) == (1, 2)


# -- through the farm -----------------------------------------------------------------------------------
def test_a_sequence_through_the_farm_equals_the_in_process_stills_frame_by_frame(shared_farm, tmp_path):
    scene = camera_sequence(frames=3)
    c = shared_farm.client
    res = c.submit(scene)
    assert res["created"] and res["tiles"] == 3 * 4
    job = shared_farm.wait_job(res["id"])
    assert job["state"] == "done", job
    assert (job["frames"], job["frame_start"], job["frame_step"], job["frame_tiles"], job["frames_done"]) == (3, 1, 1, 4, 3)
    assert 1 <= job["bvh_builds"] <= 2, "camera and material only: one BVH per worker, not one per frame"
    listing = c.frames(res["id"])
    assert listing["done"] == listing["total"] == 3 and [f["frame"] for f in listing["frames"]] == [1, 2, 3]
    assert all(f["state"] == "done" and f["counts"]["done"] == 4 for f in listing["frames"])
    one = c.frame(res["id"], 2)
    assert [t["index"] for t in one["tiles"]] == [0, 1, 2, 3] and all(t["state"] == "done" and t["worker"] for t in one["tiles"])
    for k in (1, 2, 3):
        out = tmp_path / f"f{k}.exr"
        c.fetch_frame(res["id"], k, out)
        assert_frame_is_the_still(out, scene, k)
    first, last = frame_rgba(tmp_path / "f1.exr"), frame_rgba(tmp_path / "f3.exr")
    assert not np.array_equal(first, last), "the camera moved"
    # The frames' own routes: a preview per frame, NAME.####.exr, clear errors.
    http = c.http
    # A done frame's preview is made on its first GET (none is written with the frame) and kept.
    kept = shared_farm.data / "jobs" / res["id"] / "frames" / "2.png"
    assert not kept.exists(), "a frame's preview is made when asked for, not with the frame"
    png = http.get(f"/v1/jobs/{res['id']}/frames/2/preview.png")
    assert png.status_code == 200 and png.content.startswith(b"\x89PNG")
    assert kept.read_bytes() == png.content and http.get(f"/v1/jobs/{res['id']}/frames/2/preview.png").content == png.content
    shown = png_pixels(png.content, tmp_path / "preview.png")
    expected = (srgb_encode(frame_rgba(tmp_path / "f2.exr")[..., :3]) * 255.0 + 0.5).astype(np.uint8)
    np.testing.assert_array_equal(shown, expected, err_msg="the preview is the frame, tone-mapped")
    r = http.get(f"/v1/jobs/{res['id']}/frames/3/image.exr")
    assert r.status_code == 200 and 'filename="seq.0003.exr"' in r.headers["content-disposition"]
    r = http.get(f"/v1/jobs/{res['id']}/frames/9")
    assert r.status_code == 404 and "frame: 9 is not a frame of job" in r.json()["detail"] and "frames 1-3" in r.json()["detail"]
    r = http.get(f"/v1/jobs/{res['id']}/image.exr")
    assert r.status_code == 409 and "/frames/{n}/image.exr" in r.json()["detail"]
    # Events per frame: each frame went assembling -> done.
    events = [(d["frame"], d["state"]) for k, d in c.events(res["id"], after="0-0") if k == "frame"]
    assert sorted(f for f, s in events if s == "done") == [1, 2, 3], events
    for k in (1, 2, 3):
        assert events.index((k, "assembling")) < events.index((k, "done")), events


def test_a_still_is_a_one_frame_job_with_a_frame_route(shared_farm, tmp_path):
    c = shared_farm.client
    jid = c.submit(tiny_scene(width=32, height=16, spp=2, seed=21))["id"]
    job = shared_farm.wait_job(jid)
    assert job["state"] == "done" and job["frames"] == 1 and job["frame_tiles"] == 0
    assert c.frames(jid)["frames"][0]["state"] == "done"
    c.fetch_frame(jid, 1, tmp_path / "one.exr")
    c.fetch_image(jid, tmp_path / "job.exr")
    assert (tmp_path / "one.exr").read_bytes() == (tmp_path / "job.exr").read_bytes()


def flythrough(width: int = 16, height: int = 16, tile: int = 8, spp: int = 2) -> dict:
    """examples/animation/flythrough.json (24 frames of camera keys through the Cornell box), tiny."""
    import json

    from farm_fixtures import REPO

    scene = json.loads((REPO / "examples" / "animation" / "flythrough.json").read_text())
    scene["film"].update(width=width, height=height, tile_size=tile)
    scene["integrator"].update(spp=spp, max_depth=4)
    return scene


def test_a_24_frame_flythrough_survives_a_kill_9_of_a_worker_mid_sequence(farm_factory, tmp_path):
    # 256 spp and one tile per upload: each frame's tiles take long enough, and frames finish one
    # after another rather than in bursts, so the kill lands mid-sequence (at 2 spp, or with a batch of
    # 32 uploads ending eight frames at once, the sequence could end between two polls of a loaded
    # machine). The workers still claim several tiles at once (claim_batch_seconds): the victim dies
    # holding a batch.
    scene = flythrough(spp=256)
    farm = farm_factory(workers=1, lease=1.5, env={"CLFARM_UPLOAD_BATCH_TILES": "1"})
    victim = farm.wait_workers(1)[0]["id"]
    farm.add_worker()
    farm.wait_workers(2)
    jid = farm.client.submit(scene)["id"]
    deadline, held, since = time.monotonic() + 60, None, None
    while time.monotonic() < deadline:  # a few frames in, with a tile in the victim's hands if one is seen within 1 s
        job = farm.client.job(jid)
        if job["state"] == "done":
            break
        if job["frames_done"] >= 1:  # (frames finish in bursts: a batch of uploads ends several at once)
            since = since or time.monotonic()
            held = next((t for t in job["tiles"] if t["state"] == "rendering" and t["worker"] == victim), None)
            if held is not None or time.monotonic() - since > 1.0:
                break
        time.sleep(0.02)
    assert job["state"] != "done", "the sequence ended before the kill: make it slower"
    os.kill(farm.workers[0].pid, signal.SIGKILL)
    farm.workers[0].wait()
    t_kill = time.monotonic()
    job = farm.wait_job(jid, timeout=120)
    print(f"after the kill: {time.monotonic() - t_kill:.1f} s; job {job['render_seconds']:.1f} s")
    assert job["state"] == "done" and job["frames_done"] == 24, job
    if held is not None and job["tiles"][held["index"]]["worker"] != victim:
        assert job["tiles"][held["index"]]["attempts"] >= 2, "the victim's tile was taken over"
    assert job["bvh_builds"] <= 2, "a camera-only sequence builds one BVH per worker"
    r = farm.client.http.get(f"/v1/jobs/{jid}/frames")
    assert [f["state"] for f in r.json()["frames"]] == ["done"] * 24
    # Every frame through the farm is the in-process still of scene_at(k), via the CLI's fetch pattern.
    from test_cli import clean_env, clfarm

    pattern = tmp_path / "out" / "fly.####.exr"
    got = clfarm("fetch", jid, "-o", pattern, env=clean_env(CLFARM_URL=farm.url))
    assert got.returncode == 0, got.stderr
    written = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert written == [f"fly.{k:04d}.exr" for k in range(1, 25)]
    for k in range(1, 25):
        assert_frame_is_the_still(tmp_path / "out" / f"fly.{k:04d}.exr", scene, k)


def test_cli_submit_frames_wait_retry_frame_and_fetch_one_frame(shared_farm, tmp_path):
    import json

    from test_cli import clean_env, clfarm

    env = clean_env(CLFARM_URL=shared_farm.url)
    path = tmp_path / "seq.json"
    path.write_text(json.dumps(camera_sequence(width=16, height=16, tile=8, spp=1, frames=4)))
    sub = clfarm("submit", path, "--frames", "2-4x2", "--wait", env=env)
    assert sub.returncode == 0, sub.stderr
    jid = sub.stdout.splitlines()[0].strip()
    job = shared_farm.client.job(jid)
    assert job["state"] == "done" and (job["frames"], job["frame_start"], job["frame_step"]) == (2, 2, 2)
    bad = clfarm("submit", path, "--frames", "1-9", env=env)
    assert bad.returncode == 2 and "--frames: 1-9 is outside the scene's animation frames 1-4" in bad.stderr and not bad.stdout
    before = tmp_path / "before.exr"
    one = clfarm("fetch", jid, "--frame", 4, "-o", before, env=env)
    assert one.returncode == 0 and " ".join(one.stderr.split()) == f"wrote {before} ({before.stat().st_size} bytes)", one.stderr
    # What fetch refuses, said by the function the command runs (each names its option).
    from service.cli_frames import fetch_frames

    with pytest.raises(FrameRangeError, match="--frame: 3 is not a frame of job"):
        fetch_frames(shared_farm.client, jid, tmp_path / "x.exr", 3, None)
    with pytest.raises(FrameRangeError, match="-o: .* sequence of 2 frames; name them with #"):
        fetch_frames(shared_farm.client, jid, tmp_path / "all.exr", None, None)
    # Outputs that cannot be written are named before any frame is downloaded (they were tracebacks, exit 1,
    # after the frames before them were written): a folder that is a file, a run of # too long for a file name.
    from service.output_files import OutputPathError

    blocker = tmp_path / "file"
    blocker.write_text("a file, not a folder")
    with pytest.raises(OutputPathError, match=r"--preview .*file/0002\.png: cannot be written"):
        fetch_frames(shared_farm.client, jid, tmp_path / "ok.####.exr", None, blocker / "####.png")
    assert not list(tmp_path.glob("ok.*.exr")), "nothing is written when one output cannot be"
    with pytest.raises(OutputPathError, match="-o .*: cannot be written"):
        fetch_frames(shared_farm.client, jid, tmp_path / ("#" * 300 + ".exr"), None, None)
    refused = clfarm("fetch", jid, "-o", blocker / "shot.####.exr", env=env)
    assert refused.returncode == 2 and "-o " in refused.stderr and "cannot be written" in refused.stderr, refused.stderr
    kept = shared_farm.data / "jobs" / jid / "frames" / "4.png"
    assert shared_farm.client.http.get(f"/v1/jobs/{jid}/frames/4/preview.png").status_code == 200 and kept.is_file()
    # retry --frame renders frame 4 again (it was done: all its tiles); the job is done again, the same bits.
    again = clfarm("retry", jid, "--frame", 4, env=env)
    assert again.returncode == 0 and again.stdout.split()[0] == jid, again.stderr
    assert again.stdout.split()[1] in ("queued", "running", "assembling", "done")
    job = shared_farm.wait_job(jid)
    assert job["state"] == "done" and job["frames_done"] == 2
    frame4 = shared_farm.client.frame(jid, 4)
    assert all(t["attempts"] == 1 and t["state"] == "done" for t in frame4["tiles"]), "rendered again from attempt 0"
    assert not kept.exists(), "the frame's assembly removed its old preview (the next GET makes one of the new tiles)"
    after = tmp_path / "after.exr"
    assert clfarm("fetch", jid, "--frame", 4, "-o", after, env=env).returncode == 0
    assert np.array_equal(frame_rgba(before), frame_rgba(after))
    watched = clfarm("watch", jid, env=env)
    assert watched.returncode == 0 and f"{jid} frames" in watched.stderr and "2/2" in watched.stderr, watched.stderr
    status = clfarm("status", jid, env=env)
    assert "frames 2/2 done (frames 2-4x2, 4 tiles each" in " ".join(status.stdout.split()), status.stdout
    assert "preparation:" in status.stdout and "preparation:" in watched.stderr, (status.stdout, watched.stderr)
    r = shared_farm.client.http.post(f"/v1/jobs/{jid}/frames/3/retry")
    assert r.status_code == 404 and "frame: 3 is not a frame" in r.json()["detail"]


def test_a_sequence_survives_an_api_restart_and_a_redis_restart(farm_factory, tmp_path):
    from farm_fixtures import slow_spp

    # 10 frames: a worker that batches its uploads (upload_batch_tiles) gets a frame or two ahead
    # while the API is down, and the Redis restart must still land mid-sequence.
    scene = camera_sequence(width=16, height=16, tile=8, spp=slow_spp(0.2, tile=8), frames=10)
    farm = farm_factory(workers=1, lease=3.0)
    farm.wait_workers(1)
    jid = farm.client.submit(scene)["id"]

    def wait_frames(n: int) -> None:
        deadline = time.monotonic() + 60
        while farm.client.job(jid, tiles=False)["frames_done"] < n:
            assert time.monotonic() < deadline, farm.client.job(jid, tiles=False)
            time.sleep(0.05)

    worker = farm.workers[0]
    wait_frames(1)
    farm.stop_api()
    time.sleep(1.0)  # the worker renders on; its upload retries with backoff
    # The worker is held while the API starts (seconds on a loaded machine, where it rendered the whole
    # sequence ahead and the restarts no longer landed mid-sequence): its leases may lapse meanwhile, and it
    # takes its tiles back (one worker) after SIGCONT.
    os.kill(worker.pid, signal.SIGSTOP)
    try:
        farm.start_api()
    finally:
        os.kill(worker.pid, signal.SIGCONT)
    wait_frames(3)
    os.kill(worker.pid, signal.SIGSTOP)  # (held while the state is read: the sequence cannot run to its end meanwhile)
    try:
        assert farm.client.job(jid, tiles=False)["state"] == "running", "the restarts must land mid-sequence"
        farm.redis.stop()  # SHUTDOWN: the AOF is flushed
    finally:
        os.kill(worker.pid, signal.SIGCONT)
    time.sleep(0.5)  # the worker runs on with Redis down
    farm.redis.start()
    job = farm.wait_job(jid, timeout=90)
    assert job["state"] == "done" and job["frames_done"] == 10, job
    for k in range(1, 11):
        out = tmp_path / f"f{k}.exr"
        farm.client.fetch_frame(jid, k, out)
        assert_frame_is_the_still(out, scene, k)


def test_a_moving_mesh_under_an_open_shutter_through_the_farm_equals_the_in_process_stills(shared_farm, tmp_path):
    """Motion blur of a moving mesh on the farm: each frame's tiles (spread over the workers, each worker
    building the frame's BVH over the shutter) make the in-process still of scene_at(k)."""
    from test_motion_blur_mesh import box_moving

    scene = box_moving(spp=2, tile=16)
    c = shared_farm.client
    res = c.submit(scene)
    assert res["tiles"] == 3 * 4
    job = shared_farm.wait_job(res["id"])
    assert job["state"] == "done", job
    for k in (1, 2, 3):
        out = tmp_path / f"m{k}.exr"
        c.fetch_frame(res["id"], k, out)
        assert_frame_is_the_still(out, scene, k)
    sharp = render_in_process(frame_document(box_moving(spp=2, tile=16, shutter=(0.0, 0.0)), 2))
    assert not np.allclose(frame_rgba(tmp_path / "m2.exr"), sharp.rgba, atol=1e-3), "the shutter blurred the box"
