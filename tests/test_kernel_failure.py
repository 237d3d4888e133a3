"""A scene that the device cannot run fails its tile with the device's error, and the
worker goes on serving other jobs.

Nothing is injected: the worker runs on a real PoCL device made small the way PoCL
models one (``POCL_MEMORY_LIMIT=1``: 1 GiB of global memory, so at most 256 MiB per
buffer, like a small GPU), with 32 samples per pixel per kernel launch. A scene whose
film has ``tile_size`` 1024 (valid: the contract allows it, and the scene is tiny)
needs per-sample buffers of 1024² pixels × 32 samples × 16 bytes = 512 MiB, which
``clCreateBuffer`` refuses (CL_INVALID_BUFFER_SIZE). The same worker process then
renders an ordinary job, whose image is right.
"""

from __future__ import annotations

import time

import pytest
from farm_fixtures import assert_same_image, farm_factory, render_in_process, tiny_scene  # noqa: F401

SMALL_DEVICE = {"POCL_MEMORY_LIMIT": "1", "CLFARM_SAMPLES_PER_PASS": "32", "CLFARM_WORKER_ID": "small-device"}


@pytest.fixture
def farm(farm_factory):
    farm = farm_factory(workers=0, lease=2.0)
    farm.add_worker(**SMALL_DEVICE)
    farm.wait_workers(1)
    return farm


def test_a_tile_the_device_cannot_allocate_fails_with_the_error_and_the_worker_carries_on(farm, tmp_path):
    worker = farm.workers[0]
    too_big = tiny_scene(width=16, height=16, spp=4, name="absurd tile buffer")
    too_big["film"]["tile_size"] = 1024
    jid = farm.client.submit(too_big)["id"]
    job = farm.wait_job(jid, timeout=60)

    assert job["state"] == "failed", job
    tile = job["tiles"][0]
    assert tile["state"] == "failed" and tile["worker"] == "small-device"
    assert "clCreateBuffer" in tile["error"] and "INVALID_BUFFER_SIZE" in tile["error"], tile["error"]
    assert tile["attempts"] >= 1
    assert "INVALID_BUFFER_SIZE" in job["error"]
    assert any("INVALID_BUFFER_SIZE" in line for line in job["log"]), job["log"][-5:]

    assert worker.poll() is None, "the worker process died:\n" + farm.log_tail("worker0")
    # The worker's record catches up at its next heartbeat (every lease/4 at most; later on a loaded machine).
    deadline = time.monotonic() + 30
    while True:
        me = [w for w in farm.client.workers() if w["id"] == "small-device"]
        if (me and me[0]["job"] is None) or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    assert me and me[0]["alive"] and me[0]["tiles_failed"] >= 1 and me[0]["job"] is None, me

    scene = tiny_scene(spp=4, name="after the failure")
    ok = farm.client.submit(scene)["id"]
    done = farm.wait_job(ok, timeout=60)
    assert done["state"] == "done", (done["error"], done["log"][-8:])
    assert {t["worker"] for t in done["tiles"]} == {"small-device"}
    assert worker.poll() is None
    farm.client.fetch_image(ok, tmp_path / "ok.exr")
    assert_same_image(tmp_path / "ok.exr", render_in_process(scene))
