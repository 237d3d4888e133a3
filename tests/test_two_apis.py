"""Two API instances, one Redis, one storage folder: one farm.

API A is the LocalFarm's own; API B is a second ``python -m service.cli serve``
with the same CLFARM_REDIS_URL and CLFARM_DATA (what a studio runs behind a
load balancer). One worker talks to A, the other to B, so the tile uploads
alternate between them; the job is submitted on A, watched (SSE) and read on
B, and its tiles, preview and image are read from both. The frame equals the
in-process render, and it was assembled once: the job entered ``assembling``
and ``done`` once each in its event stream (read from the beginning), the
image file is the one written at ``done`` (same inode and mtime after every
read), and the tiles were uploaded to both instances.
"""

from __future__ import annotations

import os
import time

import httpx
import pytest

from service.client import FarmClient
from service.localfarm import free_port
from service.storage import Storage
from tests.farm_fixtures import assert_same_image, render_in_process, slow_spp, start_farm, tiny_scene


@pytest.fixture
def two_apis(tmp_path):
    with start_farm(tmp_path / "data", workers=0) as farm:
        port = free_port()
        url_b = f"http://127.0.0.1:{port}"
        api_b = farm._spawn("api-b", ["serve", "--host", "127.0.0.1", "--port", str(port)], farm.env(CLFARM_URL=url_b))
        try:
            deadline = time.monotonic() + 60
            while True:
                assert api_b.poll() is None, farm.log_tail("api-b")
                try:
                    if httpx.get(url_b + "/readyz", timeout=2).status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                assert time.monotonic() < deadline, "API B did not become ready:\n" + farm.log_tail("api-b")
                time.sleep(0.05)
            farm.add_worker()  # uploads to A (the farm's CLFARM_URL)
            farm.add_worker(CLFARM_URL=url_b)  # uploads to B
            with FarmClient(url_b) as client_b:
                yield farm, client_b
        finally:
            farm._terminate(api_b, 10)


def test_two_api_instances_serve_one_farm(two_apis, tmp_path):
    farm, b = two_apis
    a = farm.client
    farm.wait_workers(2)
    # Tiles that take a while, so that both workers (one per API) get some.
    scene = tiny_scene(width=64, height=48, tile=16, spp=slow_spp(0.15))
    res = a.submit(scene)
    jid = res["id"]
    assert b.job(jid)["state"] in ("queued", "running"), "B sees what A enqueued"
    events = list(b.events(jid, after="0-0"))  # watched on B, from the job's first event
    states = [d["state"] for kind, d in events if kind == "state"]
    assert states.count("assembling") == 1 and states.count("done") == 1, states
    assert a.job(jid)["state"] == b.job(jid)["state"] == "done"

    written = os.stat(Storage(farm.data).image_path(jid))
    a.fetch_image(jid, tmp_path / "a.exr")
    b.fetch_image(jid, tmp_path / "b.exr")
    assert (tmp_path / "a.exr").read_bytes() == (tmp_path / "b.exr").read_bytes()
    assert_same_image(tmp_path / "b.exr", render_in_process(scene))

    # Every tile and the preview read from either instance.
    n = res["tiles"]
    for i in range(n):
        client = a if i % 2 else b
        assert client.http.get(f"/v1/jobs/{jid}/tiles/{i}.exr").status_code == 200
    for client in (a, b):
        assert client.http.get(f"/v1/jobs/{jid}/preview.png").status_code == 200

    # The tiles went to both instances (each worker uploads to its own), and the frame was written once.
    workers = {t["worker"] for t in b.job(jid)["tiles"]}
    assert len(workers) == 2, f"one worker rendered every tile ({workers}): the test would not alternate uploads"
    now = os.stat(Storage(farm.data).image_path(jid))
    assert (now.st_ino, now.st_mtime_ns) == (written.st_ino, written.st_mtime_ns), "the frame was written again"
