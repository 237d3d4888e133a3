"""Tile uploads against a real API and Redis (no workers): a forged upload (a guessed
fence, another worker's id) is a 409 that stores nothing, and a tile EXR with a
non-finite pixel, weight or clfarm:seconds is a 422 naming it that leaves no file behind,
after which the job still finishes (nothing was half-written)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from farm_fixtures import api_farm, tiny_scene  # noqa: F401

from service.protocol.queue import Queue, connect
from service.protocol.tile_exr import read_exr_bytes
from service.protocol.tile_result import TileResult
from service.scene import tile_grid, validate_scene
from service.scene.tiles import splat_region


@pytest.fixture
def queue(api_farm):
    q = Queue(connect(api_farm.redis_url), lease_seconds=api_farm.settings.lease_seconds)
    yield q
    q.r.close()


def tile_exr(scene: dict, n: int, seconds: float = 0.25, poison: str | None = None, writer: str = "own") -> bytes:
    """Tile ``n``'s EXR as a worker writes it (``writer`` "own": `tile_exr`'s layout, which the API
    reads in memory) or zip-compressed by OpenImageIO ("oiio": the API's general reader, from a file)."""
    film = validate_scene(scene).film
    tile = tile_grid(film)[n]
    region = splat_region(tile, film)
    rh, rw = region.height, region.width
    result = TileResult(
        tile=tile,
        region=region,
        sum_wl=np.full((rh, rw, 4), 0.5, np.float32),
        sum_w=np.ones((rh, rw), np.float32),
        aov_sum=np.zeros((tile.height, tile.width, 7), np.float32),
        aov_count=np.ones((tile.height, tile.width), np.float32),
        samples=tile.pixels,
        seconds=seconds,
    )
    if poison == "pixel":
        result.sum_wl[1, 2, 0] = np.nan
    elif poison == "weight":
        result.sum_w[0, 0] = np.inf
    if writer == "own":
        return result.to_exr_bytes(film.width, film.height)
    import OpenImageIO as oiio

    with tempfile.TemporaryDirectory() as tmp:
        result.write_exr(Path(tmp) / "t.exr", film.width, film.height)
        buf = oiio.ImageBuf(str(Path(tmp) / "t.exr"))  # zip-compressed: not the in-memory reader's layout
        buf.specmod().attribute("compression", "zip")
        assert buf.write(str(Path(tmp) / "z.exr")), buf.geterror()
        data = (Path(tmp) / "z.exr").read_bytes()
    assert read_exr_bytes(data) is None, "a compressed file goes to the general reader"
    return data


def put(farm, job: str, n: int, fence: str, worker: str, body: bytes):
    return farm.client.http.put(
        f"/v1/jobs/{job}/tiles/{n}.exr", params={"fence": fence, "worker": worker}, content=body, headers={"content-type": "image/x-exr"}
    )


def test_a_forged_upload_is_refused_and_stores_nothing(api_farm, queue):
    scene = tiny_scene(width=16, height=16, tile=16, name="forge")
    jid = api_farm.client.submit(scene)["id"]
    task, _ = queue.claim("w-honest")
    assert task.job == jid
    body = tile_exr(scene, 0)
    for fence, worker in (("1", "w-forger"), ("0000000000000001", "w-forger"), (task.fence, "w-forger"), ("1", "w-honest")):
        r = put(api_farm, jid, 0, fence, worker, body)
        assert r.status_code == 409, (fence, worker, r.text)
        assert ("fence" if fence != task.fence else "worker") in r.json()["detail"]
        assert task.fence not in r.json()["detail"] or fence == task.fence, "the current fence is never disclosed"
    assert put(api_farm, jid, 0, "not-hex!", "w-forger", body).status_code == 422
    assert api_farm.client.http.get(f"/v1/jobs/{jid}/tiles/0.exr").status_code == 409, "nothing was stored"
    t = api_farm.client.job(jid)["tiles"][0]
    assert (t["state"], t["worker"]) == ("rendering", "w-honest")
    r = put(api_farm, jid, 0, task.fence, "w-honest", body)
    assert r.status_code == 200 and r.json()["status"] == "finalize"
    assert put(api_farm, jid, 0, task.fence, "w-honest", body).json()["status"] == "duplicate"
    assert put(api_farm, jid, 0, task.fence, "w-forger", body).status_code == 409


@pytest.mark.parametrize(
    "poison, field, writer",
    [
        ("pixel", "channel R", "own"),
        ("weight", "channel W", "own"),
        ("nan-seconds", "clfarm:seconds", "own"),
        ("inf-seconds", "clfarm:seconds", "own"),
        ("pixel", "channel R", "oiio"),
        ("inf-seconds", "clfarm:seconds", "oiio"),
    ],
)
def test_non_finite_values_in_a_tile_are_a_422_and_the_job_still_finishes(api_farm, queue, poison, field, writer):
    scene = tiny_scene(width=16, height=16, tile=16, name=f"nan-{poison}-{writer}")
    jid = api_farm.client.submit(scene)["id"]
    task, _ = queue.claim("w1")
    assert task.job == jid
    seconds = {"nan-seconds": float("nan"), "inf-seconds": float("inf")}.get(poison, 0.25)
    body = tile_exr(scene, 0, seconds=seconds, poison=poison if poison in ("pixel", "weight") else None, writer=writer)
    r = put(api_farm, jid, 0, task.fence, "w1", body)
    assert r.status_code == 422 and field in r.json()["detail"], r.text
    job = api_farm.client.job(jid)
    assert job["state"] == "running" and job["tiles"][0]["state"] == "rendering" and job["counts"]["done"] == 0
    # Vetted in memory (own layout) or from the temporary file OpenImageIO read (that is gone): no tile was stored.
    tiles = api_farm.data / "jobs" / jid / "tiles"
    assert not (tiles.is_dir() and list(tiles.iterdir())), list(tiles.iterdir())
    good = tile_exr(scene, 0, writer=writer)
    r = put(api_farm, jid, 0, task.fence, "w1", good)
    assert r.status_code == 200 and r.json()["status"] == "finalize", r.text
    assert [p.name for p in tiles.iterdir()] == ["0.exr"]  # stored under its name, nothing else left
    assert (tiles / "0.exr").read_bytes() == good, "stored exactly as uploaded"
    assert api_farm.wait_job(jid, timeout=60)["state"] == "done"
