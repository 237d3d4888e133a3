"""Bidirectional path tracing through the farm: each tile's light image (light tracing's
splats, anywhere on the film) travels in its tile EXR and is summed at assembly.

* A bdpt job rendered by two worker processes equals the in-process render, also when
  the worker of a tile is killed with -9 mid-tile (the tile is rendered again elsewhere,
  its light image with it, and counted once).
* Against the real API (no workers): a light image is counted once however often its tile
  is uploaded (at-least-once delivery); one outside the film, or on a job that is not
  bdpt, is a 422 naming it.
"""

from __future__ import annotations

import copy
import json
import os
import signal
import time

import numpy as np
import pytest
from farm_fixtures import api_farm, assert_same_image, render_in_process, shared_farm, tiny_scene  # noqa: F401

from service.imaging.assemble import FilmAccumulator
from service.imaging.light_image import LightImage
from service.protocol.queue import Queue, connect
from service.protocol.tile_result import TileResult
from service.scene import tile_grid, validate_scene
from tests.scenes import cornell_path
from worker.render import SceneRenderer


def bdpt_scene(name: str = "bdpt", spp: int = 8, height: int = 32) -> dict:
    d = json.loads(cornell_path().read_text())
    d["name"] = name
    d["film"].update(width=32, height=height, tile_size=16)  # the Gaussian filter: splats reach past tiles
    d["integrator"] = {"type": "bdpt", "spp": spp, "max_depth": 4, "seed": 5}
    return d


def test_a_bdpt_job_through_the_farm_equals_the_in_process_render(shared_farm, tmp_path):
    scene = bdpt_scene()
    reference = render_in_process(scene)
    jid = shared_farm.client.submit(scene)["id"]
    job = shared_farm.wait_job(jid)
    assert job["state"] == "done", job
    shared_farm.client.fetch_image(jid, tmp_path / "farm.exr")
    assert_same_image(tmp_path / "farm.exr", reference)
    for n in range(4):
        r = shared_farm.client.http.get(f"/v1/jobs/{jid}/tiles/{n}.exr")
        light = TileResult.from_exr_bytes(r.content).light
        assert light is not None and light.width > 16 and float(light.rgb.sum()) > 0.0, n


def test_kill_9_mid_tile_and_the_bdpt_image_is_still_right(shared_farm, tmp_path):
    """On the module's farm (its last use: worker 0 is killed), whose lease is 2 s."""
    scene = bdpt_scene(name="bdpt-kill", spp=384, height=16)  # two tiles of 3 passes (~1 s each here)
    reference = render_in_process(scene)
    farm = shared_farm
    victim = farm.worker_ids[0]
    farm.wait_workers(2)
    jid = farm.client.submit(scene)["id"]
    deadline, caught = time.monotonic() + 60, None
    while caught is None and time.monotonic() < deadline:
        caught = next(
            (t for t in farm.client.job(jid)["tiles"] if t["state"] == "rendering" and (t["progress"] or 0) > 0 and t["worker"] == victim),
            None,
        )
        time.sleep(0.02)
    assert caught is not None, "no tile of the victim was caught mid-render"
    os.kill(farm.workers[0].pid, signal.SIGKILL)
    farm.workers[0].wait()
    job = farm.wait_job(jid, timeout=90)
    assert job["state"] == "done", job
    taken = job["tiles"][caught["index"]]
    assert taken["worker"] != victim and taken["attempts"] == 2
    farm.client.fetch_image(jid, tmp_path / "out.exr")
    assert_same_image(tmp_path / "out.exr", reference)


@pytest.fixture
def queue(api_farm):
    q = Queue(connect(api_farm.redis_url), lease_seconds=api_farm.settings.lease_seconds)
    yield q
    q.r.close()


def put(farm, job: str, n: int, fence: str, worker: str, body: bytes):
    return farm.client.http.put(
        f"/v1/jobs/{job}/tiles/{n}.exr", params={"fence": fence, "worker": worker}, content=body, headers={"content-type": "image/x-exr"}
    )


def test_light_images_count_once_and_are_validated(api_farm, queue, tmp_path):
    scene = bdpt_scene(name="bdpt-uploads", spp=4)
    sc = validate_scene(scene)
    renderer = SceneRenderer(sc)
    results = [renderer.render_tile(t) for t in tile_grid(sc.film)]
    acc = FilmAccumulator(sc.film)
    for r in results:
        acc.add(r)
    expected = acc.image()
    jid = api_farm.client.submit(scene)["id"]
    tasks = {}
    for _ in results:
        task, _ = queue.claim("w-a")
        assert task.job == jid
        tasks[task.tile] = task

    def body(r: TileResult) -> bytes:
        return r.to_exr_bytes(sc.film.width, sc.film.height)

    outside = copy.copy(results[0])
    outside.light = LightImage(30, 30, np.ones((4, 4, 3), np.float32))
    resp = put(api_farm, jid, 0, tasks[0].fence, "w-a", body(outside))
    assert resp.status_code == 422 and "light image" in resp.json()["detail"], resp.text
    for n, r in enumerate(results):
        first = put(api_farm, jid, n, tasks[n].fence, "w-a", body(r))
        assert first.status_code == 200, first.text
        if n == 0:  # delivered twice: counted once
            assert put(api_farm, jid, n, tasks[n].fence, "w-a", body(r)).json()["status"] == "duplicate"
    assert api_farm.wait_job(jid, timeout=60)["state"] == "done"
    api_farm.client.fetch_image(jid, tmp_path / "farm.exr")
    assert_same_image(tmp_path / "farm.exr", expected)

    plain = tiny_scene(width=16, height=16, tile=16, spp=1, name="not-bdpt")
    path_job = api_farm.client.submit(plain)["id"]
    task, _ = queue.claim("w-b")
    assert task.job == path_job
    psc = validate_scene(plain)
    foreign = SceneRenderer(psc).render_tile(tile_grid(psc.film)[0])
    foreign.light = LightImage(0, 0, np.ones((2, 2, 3), np.float32))
    resp = put(api_farm, path_job, 0, task.fence, "w-b", foreign.to_exr_bytes(16, 16))
    assert resp.status_code == 422 and "light image" in resp.json()["detail"], resp.text
    foreign.light = None
    assert put(api_farm, path_job, 0, task.fence, "w-b", foreign.to_exr_bytes(16, 16)).status_code == 200
