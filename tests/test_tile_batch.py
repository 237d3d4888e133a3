"""Batched tile uploads (``PUT /v1/jobs/{id}/tile-batch``, worker/loop.py's batches): each tile
of a batch is checked, stored and answered on its own, and a worker killed with -9 while it
holds rendered tiles waiting for their batch loses none of them and doubles none.
Real redis-server, real API over HTTP, real worker processes and kernels."""

from __future__ import annotations

import os
import signal
import socket
import time

import httpx
import numpy as np
import pytest
from farm_fixtures import api_farm, assert_same_image, render_in_process, slow_spp, start_farm, tiny_scene  # noqa: F401

from service.protocol.queue import Queue, connect
from service.protocol.tile_result import TileResult
from service.scene import tile_grid, validate_scene
from service.scene.tiles import splat_region
from worker.api_client import ApiClient


def _tile_exr(scene, task) -> bytes:
    """A valid result EXR of the task's tile (flat values: what is checked here is the handling)."""
    film = scene.film
    tile = tile_grid(film)[task.tile]
    region = splat_region(tile, film)
    rh, rw = region.height, region.width
    result = TileResult(
        tile, region, np.full((rh, rw, 4), 0.5, np.float32), np.ones((rh, rw), np.float32),
        np.zeros((tile.height, tile.width, 7), np.float32), np.full((tile.height, tile.width), 2, np.float32),
        samples=tile.pixels * 2, seconds=0.01,
    )  # fmt: skip
    result.sample_range = task.samples or (0, 2)
    return result.to_exr_bytes(film.width, film.height)


def test_each_tile_of_a_batch_is_answered_on_its_own(api_farm, tmp_path):  # noqa: F811
    raw = tiny_scene(width=32, height=32, tile=16, spp=2, name="batch")
    scene = validate_scene(raw)
    job = api_farm.client.submit(raw, no_cache=True)["id"]
    queue = Queue(connect(api_farm.redis_url))
    queue.heartbeat("bw", {"host": "test"})
    tasks = []
    while len(tasks) < 4:
        task, _, _ = queue.claim_for("bw", held=tasks)
        assert task is not None
        if task.job == job:
            tasks.append(task)
    a, b, c, d = tasks
    api = ApiClient(api_farm.url, None, tmp_path / "assets")
    try:
        stale = "0" * 16 if b.fence != "0" * 16 else "1" * 16
        outcomes = api.upload_tiles(
            job, "bw", [(a.tile, a.fence, _tile_exr(scene, a)), (b.tile, stale, _tile_exr(scene, b)), (c.tile, c.fence, b"not an exr")],
            keep_trying=lambda: True,
        )  # fmt: skip
        assert [o["tile"] for o in outcomes] == [a.tile, b.tile, c.tile]
        assert outcomes[0]["status"] == "ok" and outcomes[0]["done"] == 1
        assert (outcomes[1]["status"], outcomes[1]["error"]) == ("refused", 409) and "fence" in outcomes[1]["detail"]
        assert (outcomes[2]["status"], outcomes[2]["error"]) == ("refused", 422) and "body" in outcomes[2]["detail"]
        # a's upload delivered again (at least once) is a duplicate; b and c are still the worker's to send
        again = api.upload_tiles(job, "bw", [(a.tile, a.fence, _tile_exr(scene, a)), (d.tile, d.fence, _tile_exr(scene, d))], lambda: True)
        assert [o["status"] for o in again] == ["duplicate", "ok"]
        counts = api_farm.client.job(job, tiles=False)["counts"]
        assert counts["done"] == 2
        # the batch's own fields are checked before anything is stored, each named
        url = f"{api_farm.url}/v1/jobs/{job}/tile-batch"
        bad = [
            ({"tiles": "1,2", "fences": b.fence, "sizes": "3,3"}, "tiles, fences, sizes"),
            ({"tiles": "1,x", "fences": f"{b.fence},{c.fence}", "sizes": "3,3"}, "tiles:"),
            ({"tiles": f"{b.tile}", "fences": "zz", "sizes": "3"}, "fences:"),
            ({"tiles": f"{b.tile}", "fences": b.fence, "sizes": "4"}, "sizes:"),
        ]
        for params, field in bad:
            r = httpx.put(url, params={**params, "worker": "bw"}, content=b"abc")
            assert r.status_code == 422 and field in r.json()["detail"], (params, r.text)
        assert api_farm.client.job(job, tiles=False)["counts"]["done"] == 2
    finally:
        api.close()


def test_kill_9_of_a_worker_holding_a_batch_loses_and_doubles_nothing(tmp_path):
    # 16 tiles of 8x8 of ~0.15 s each; the victim batches all it renders (it uploads only when the queue runs
    # dry) and works alone until it is killed holding at least 4: with a second worker from the start, a loaded
    # machine could let that one claim the rest first, and the victim's dry queue then sent its batch.
    # The other worker, started after the kill, batches by 4 and takes over the victim's.
    raw = tiny_scene(width=32, height=32, tile=8, spp=slow_spp(0.15, tile=8), seed=3, name="batchkill")
    reference = render_in_process(raw)
    with start_farm(tmp_path / "farm", workers=0, lease=1.0) as farm:
        victim = farm.add_worker(CLFARM_WORKER_ID="victim", CLFARM_UPLOAD_BATCH_TILES="64", CLFARM_UPLOAD_BATCH_SECONDS="60")
        farm.wait_workers(1)
        jid = farm.client.submit(raw, no_cache=True)["id"]
        deadline = time.monotonic() + 60
        while True:  # the victim holds rendered tiles, none uploaded
            tiles = farm.client.job(jid)["tiles"]
            held = [t for t in tiles if t["state"] == "rendering" and t["worker"] == "victim"]
            if len(held) >= 4:
                break
            assert time.monotonic() < deadline, tiles
            time.sleep(0.02)
        os.kill(victim.pid, signal.SIGKILL)
        victim.wait()
        # The other worker claims one tile at a time (as it would not once calibrated: claim_batch_seconds).
        farm.add_worker(CLFARM_UPLOAD_BATCH_TILES="4", CLFARM_CLAIM_BATCH_SECONDS="0")
        assert not [t for t in farm.client.job(jid)["tiles"] if t["state"] == "done" and t["worker"] == "victim"]
        job = farm.wait_job(jid, timeout=90)
        assert job["state"] == "done", job
        assert job["counts"]["done"] == len(job["tiles"]) == 16
        retaken = [t for t in job["tiles"] if t["attempts"] == 2]
        assert len(retaken) >= 4 and all(t["worker"] != "victim" for t in retaken)
        assert sum(t["attempts"] for t in job["tiles"]) == 16 + len(retaken)  # nothing rendered twice but the victim's
        farm.client.fetch_image(jid, tmp_path / "out.exr")
        assert_same_image(tmp_path / "out.exr", reference)


def test_a_batch_over_the_apis_upload_limit_goes_in_parts(api_farm):  # noqa: F811
    """The module's farm takes 64 KB a request (max_upload_bytes): a worker that claims and batches a whole job's
    36 tiles (~240 KB together) had its batch refused with 413 and every tile failed (the job with them); the
    batch now goes in halves until each part fits, and each tile is rendered once."""
    _cancel_unfinished(api_farm)
    raw = tiny_scene(width=48, height=48, tile=8, spp=2, seed=4, name="parts")
    with api_farm.own_workers() as farm:
        proc = farm.add_worker(CLFARM_CLAIM_BATCH_SECONDS="30", CLFARM_UPLOAD_BATCH_TILES="64", CLFARM_UPLOAD_BATCH_SECONDS="60")
        farm.wait_workers(1)
        job = farm.wait_job(farm.client.submit(raw, no_cache=True)["id"], timeout=120)
        assert job["state"] == "done", (job.get("error"), farm.log_tail(farm.log_name(proc), 20))
        assert sum(t["attempts"] for t in job["tiles"]) == 36


def _cancel_unfinished(farm) -> None:
    """(the module's first test leaves a job behind, whose tiles a worker would take over)"""
    for job in farm.client.jobs()["jobs"]:
        if job["state"] not in ("done", "failed", "cancelled"):
            farm.client.cancel(job["id"])


def test_a_higher_priority_job_the_worker_cannot_take_does_not_undo_its_batches(api_farm):  # noqa: F811
    """A job of a higher band that needs a tag this worker lacks waits all along: the worker's check for higher
    work (worker/loop.py: _higher_priority_waits) reads true each time. It gave its whole batch back after every
    tile (36 tiles of ~0.1 s: 18 releases, hundreds of claim and release events); now the checks space out after a release
    whose claim got nothing of the higher band, and the job renders each tile once."""
    _cancel_unfinished(api_farm)
    raw = tiny_scene(width=48, height=48, tile=8, spp=slow_spp(0.1, tile=8), seed=4, name="behind")
    with api_farm.own_workers() as farm:
        proc = farm.add_worker(CLFARM_WORKER_ID="pw", CLFARM_CLAIM_BATCH_SECONDS="30")
        farm.wait_workers(1)
        high = farm.client.submit(raw, no_cache=True, priority=90, require_tags="nobody-has-this")["id"]
        low = farm.client.submit(raw, no_cache=True)["id"]
        job = farm.wait_job(low, timeout=120)
        assert job["state"] == "done", (job.get("error"), farm.log_tail(farm.log_name(proc), 30))
        assert sum(t["attempts"] for t in job["tiles"]) == 36
        releases = [line for line in farm.log_tail(farm.log_name(proc), 5000).splitlines() if "tiles claimed and not started" in line]
        assert 1 <= len(releases) <= 8, releases  # measured: 18 before, 4 after (tiles of ~0.1 s)
        assert farm.client.job(high, tiles=False)["state"] == "queued"
        farm.client.cancel(high)


def test_an_api_killed_mid_batch_stores_and_completes_none_of_it_and_the_retry_all(tmp_path):
    # The API dies with -9 while a batch's body is half received: nothing of the batch is stored or
    # completed (the tiles stay the worker's, their leases renewed), and the batch sent again to the
    # restarted API completes every tile, each once, with the claims it was rendered under.
    raw = tiny_scene(width=32, height=32, tile=16, spp=2, name="apikill")
    scene = validate_scene(raw)
    with start_farm(tmp_path / "farm", workers=0, lease=30.0) as farm:
        job = farm.client.submit(raw, no_cache=True)["id"]
        queue = Queue(connect(farm.redis_url))
        queue.heartbeat("bw", {"host": "test"})
        tasks = []
        while (task := queue.claim_for("bw", held=tasks)[0]) is not None:
            tasks.append(task)
        assert len(tasks) == 4
        tiles = [(t.tile, t.fence, _tile_exr(scene, t)) for t in tasks]
        body = b"".join(exr for _, _, exr in tiles)
        query = f"worker=bw&tiles={','.join(str(t) for t, _, _ in tiles)}&fences={','.join(f for _, f, _ in tiles)}"
        query += f"&sizes={','.join(str(len(exr)) for _, _, exr in tiles)}"
        host, port = farm.url.removeprefix("http://").rsplit(":", 1)
        with socket.create_connection((host, int(port)), timeout=10) as s:
            head = f"PUT /v1/jobs/{job}/tile-batch?{query} HTTP/1.1\r\nHost: {host}\r\nContent-Length: {len(body)}\r\n"
            s.sendall((head + "Content-Type: application/octet-stream\r\n\r\n").encode() + body[: len(body) - len(tiles[-1][2]) // 2])
            time.sleep(0.3)  # the API has read what came: three tiles and half of the fourth
            farm.api.kill()
            farm.api.wait()
        assert not list((tmp_path / "farm").glob(f"**/jobs/{job}/tiles/*.exr")), "nothing stored"
        assert queue.task_states(job, "tile", [t.tile for t in tasks]) == ["rendering"] * 4
        farm.start_api()
        api = ApiClient(farm.url, None, tmp_path / "assets")
        try:
            outcomes = api.upload_tiles(job, "bw", tiles, keep_trying=lambda: True)
        finally:
            api.close()
        assert [o["status"] for o in outcomes] == ["ok", "ok", "ok", "finalize"]
        done = farm.wait_job(job, timeout=30)
        assert done["state"] == "done", done
        assert [(t["state"], t["worker"], t["attempts"]) for t in done["tiles"]] == [("done", "bw", 1)] * 4


def test_a_torn_tile_file_is_never_taken_for_the_tile_and_its_next_upload_replaces_it(api_farm, tmp_path):  # noqa: F811
    # A tile's first write creates its file under its own name (no temporary file, no rename):
    # an API killed mid-write leaves a torn file there, of a tile not done. That file is not
    # served as the tile, and the tile's next upload (the worker sends it again) replaces it whole.
    raw = tiny_scene(width=32, height=16, tile=16, spp=2, name="torn")
    scene = validate_scene(raw)
    job = api_farm.client.submit(raw, no_cache=True)["id"]
    queue = Queue(connect(api_farm.redis_url))
    queue.heartbeat("tw", {"host": "test"})
    tasks: list = []
    while len([t for t in tasks if t.job == job]) < 2:
        task, _, _ = queue.claim_for("tw", held=tasks)
        assert task is not None
        tasks.append(task)
    torn_task, fresh_task = [t for t in tasks if t.job == job]
    [tiles_dir] = api_farm.data.glob(f"**/jobs/{job}")
    torn_path = tiles_dir / "tiles" / f"{torn_task.tile}.exr"
    torn_path.parent.mkdir(parents=True, exist_ok=True)
    exr = _tile_exr(scene, torn_task)
    torn_path.write_bytes(exr[: len(exr) // 2])  # what the killed API wrote of it
    url = f"{api_farm.url}/v1/jobs/{job}/tiles/{torn_task.tile}.exr"
    assert httpx.get(url).status_code == 409, "a file of a tile not done is not the tile"
    api = ApiClient(api_farm.url, None, tmp_path / "assets")
    try:
        assert api.upload_tile(job, torn_task.tile, torn_task.fence, "tw", exr, lambda: True)["status"] == "ok"
        fresh = _tile_exr(scene, fresh_task)
        assert api.upload_tile(job, fresh_task.tile, fresh_task.fence, "tw", fresh, lambda: True)["status"] == "finalize"
    finally:
        api.close()
    assert torn_path.read_bytes() == exr
    fresh_path = torn_path.with_name(f"{fresh_task.tile}.exr")
    assert fresh_path.read_bytes() == fresh and (fresh_path.stat().st_mode & 0o777) == 0o600
    assert not [p for p in torn_path.parent.iterdir() if p.name.startswith(".")], "no temporary file left"
    got = httpx.get(url)
    assert got.status_code == 200 and got.content == exr
