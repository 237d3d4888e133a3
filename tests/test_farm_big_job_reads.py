"""A big job's reads are bounded by a page, not by the job (service/api/tile_page_replies.py,
service/protocol/tile_pages.py): GET /v1/jobs/{id} without tiles stays small, its tile pages return each
tile once, the frames listing pages, a frame's route reads one frame, and bad page values are 422s naming
the parameter. The job (20 frames x 1024 tiles, enqueued in chunks of 2000) is never rendered."""

from __future__ import annotations

import time

import pytest
from farm_fixtures import TestFarm, start_farm, tiny_scene

from service.protocol.queue import connect

FRAMES, FRAME_TILES = 20, (256 // 8) ** 2
TOTAL = FRAMES * FRAME_TILES  # 20 480 tasks


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    with start_farm(tmp_path_factory.mktemp("bigreads"), workers=0, enqueue_chunk=2000) as farm:
        yield farm


@pytest.fixture(scope="module")
def job_id(farm: TestFarm) -> str:
    scene = tiny_scene(256, 256, tile=8, spp=1)
    scene["animation"] = {"start": 1, "end": FRAMES}
    jid = farm.client.submit(scene, require_tags="no-such-worker")["id"]
    r = connect(farm.redis_url)
    deadline = time.monotonic() + 60
    while r.hexists(f"clfarm:job:{jid}", "enqueued"):  # every chunk enqueued: each tile has its state
        assert time.monotonic() < deadline, "the job's enqueue not done within 60 s"
        time.sleep(0.05)
    r.close()
    return jid


def _get(farm: TestFarm, path: str, **params):
    return farm.client.http.get(path, params=params)


def test_the_job_without_tiles_is_small_and_whole_pages_give_each_tile_once(farm: TestFarm, job_id: str):
    bare = _get(farm, f"/v1/jobs/{job_id}", tiles="false")
    assert bare.status_code == 200 and bare.json()["tiles"] is None
    assert bare.json()["counts"] == {**bare.json()["counts"], "total": TOTAL, "queued": TOTAL}
    assert len(bare.content) < 8000, len(bare.content)  # the job alone: no per-tile bytes
    assert farm.client.job(job_id, tiles=False)["tiles"] is None  # the client's argument reaches the API
    seen, start, pages = [], 0, 0
    while start is not None:
        page = farm.client.job(job_id, tiles_from=start, tiles_limit=7000)
        assert len(page["tiles"]) == min(7000, TOTAL - start)
        assert all(t["state"] == "queued" for t in page["tiles"])
        seen += [t["index"] for t in page["tiles"]]
        start, pages = page["tiles_next"], pages + 1
    assert seen == list(range(TOTAL)) and pages == 3
    default = farm.client.job(job_id)  # the default page: the first 10 000 tiles
    assert [t["index"] for t in default["tiles"]] == list(range(10_000)) and default["tiles_next"] == 10_000
    past = farm.client.job(job_id, tiles_from=TOTAL + 5)
    assert past["tiles"] == [] and past["tiles_next"] is None


@pytest.mark.parametrize(
    "params, name",
    [
        ({"tiles_limit": 10_001}, "tiles_limit"),
        ({"tiles_limit": 0}, "tiles_limit"),
        ({"tiles_from": -1}, "tiles_from"),
        ({"tiles": "maybe"}, "tiles"),
    ],
)
def test_bad_tile_page_values_are_422_naming_the_parameter(farm: TestFarm, job_id: str, params: dict, name: str):
    resp = _get(farm, f"/v1/jobs/{job_id}", **params)
    assert resp.status_code == 422
    assert any(e.startswith(f"query.{name}:") for e in resp.json()["errors"]), resp.json()


def test_the_frames_listing_pages_and_a_frame_reads_its_own_tiles(farm: TestFarm, job_id: str):
    whole = farm.client.frames(job_id)  # 20 480 tiles: within one page's 50 000
    assert [f["frame"] for f in whole["frames"]] == list(range(1, FRAMES + 1)) and whole["next"] is None
    assert whole["total"] == FRAMES and whole["done"] == 0
    assert all(f["counts"]["queued"] == FRAME_TILES and f["tiles"] is None for f in whole["frames"])
    frames, start = [], 1
    while start is not None:
        page = farm.client.frames(job_id, start=start, limit=7)
        frames += [f["frame"] for f in page["frames"]]
        start = page["next"]
    assert frames == list(range(1, FRAMES + 1))
    one = farm.client.frame(job_id, 5)
    assert [t["index"] for t in one["tiles"]] == list(range(FRAME_TILES)) and one["counts"]["queued"] == FRAME_TILES
    assert _get(farm, f"/v1/jobs/{job_id}/frames", **{"from": FRAMES + 1}).status_code == 404
    bad = _get(farm, f"/v1/jobs/{job_id}/frames", limit=0)
    assert bad.status_code == 422 and any(e.startswith("query.limit:") for e in bad.json()["errors"])
