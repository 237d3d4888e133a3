"""Prepared BVHs on the farm: the first worker that builds a geometry's BVH stores it with the
API; a fresh worker, or a later job with the same geometry, fetches it instead of building;
a hostile blob under the right key is refused and the BVH built, the image unchanged."""

from __future__ import annotations

import asyncio
import signal
import time

import httpx
import numpy as np
import pytest
from farm_fixtures import assert_same_image, render_in_process, start_farm, tiny_scene

from service.prepared_store import PreparedStore
from service.scene import validate_scene
from worker.bvh import prepared
from worker.scene_compile import compile_scene

CLIENT, WORKER = "prep-client", "prep-worker"


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    with start_farm(tmp_path_factory.mktemp("prepared") / "data", workers=1, token=CLIENT, worker_token=WORKER) as f:
        f.wait_workers(1)
        yield f


def _worker_counts(farm) -> dict:
    time.sleep(1.2)  # the next heartbeat carries the counts
    (w,) = [w for w in farm.client.workers() if w["alive"]]
    return {"built": w["bvh_built"], "fetched": w["bvh_fetched"], "id": w["id"]}


def _fresh_worker(farm) -> None:
    """Stop the live worker (SIGTERM) and start another: a new process, nothing resident."""
    live = farm.workers[-1]
    live.send_signal(signal.SIGTERM)
    live.wait(timeout=15)
    farm.add_worker()
    farm.wait_workers(1)


def _key(scene: dict) -> str:
    cs = compile_scene(validate_scene(scene))
    return prepared.geometry_key(cs.triangles, cs.spheres, cs.parallelograms)


def _render(farm, scene: dict, tmp_path, name: str) -> None:
    jid = farm.client.submit(scene)["id"]
    job = farm.wait_job(jid)
    assert job["state"] == "done", job
    out = tmp_path / f"{name}.exr"
    farm.client.fetch_image(jid, out)
    assert_same_image(out, render_in_process(scene))


def test_a_fresh_worker_fetches_the_bvh_another_worker_built(farm, tmp_path):
    scene = tiny_scene(spp=2, seed=11)
    _render(farm, scene, tmp_path, "first")
    before = _worker_counts(farm)
    assert before["built"] >= 1
    key = _key(scene)
    assert PreparedStore(farm.data / "prepared", 1 << 40).get(key) is not None, "the builder stored it"
    _fresh_worker(farm)
    moved = {**scene, "camera": {"eye": [0.5, 1.2, 3.5], "target": [0, 0.5, 0], "fov": 45}}  # same geometry, a new job
    _render(farm, moved, tmp_path, "moved")
    after = _worker_counts(farm)
    assert after["id"] != before["id"] and after == {"built": 0, "fetched": 1, "id": after["id"]}


def test_a_hostile_blob_under_the_right_key_is_refused_and_the_bvh_built(farm, tmp_path):
    scene = tiny_scene(spp=2, seed=12)
    scene["shapes"][0]["center"] = [0.1, 0.6, 0.0]  # geometry no job has had
    key = _key(scene)
    cs = compile_scene(validate_scene(scene))
    from worker.bvh.build import build_bvh

    good = prepared.to_bytes(build_bvh(cs.triangles, cs.spheres, pairs=cs.parallelograms))
    bad = bytearray(good)
    bad[-4:] = np.int32(10**6).tobytes()  # the last lane of the last packet's id row: far out of range
    worker = httpx.Client(base_url=farm.url, headers={"Authorization": f"Bearer {WORKER}"})
    assert worker.put(f"/v1/prepared/{key}", content=bytes(bad)).status_code == 204
    before = _worker_counts(farm)
    _render(farm, scene, tmp_path, "hostile")
    counts = _worker_counts(farm)
    assert (counts["built"] - before["built"], counts["fetched"] - before["fetched"]) == (1, 0), farm.log_tail(
        f"worker{len(farm.workers) - 1}", 30
    )
    assert "prepared BVH" in farm.log_tail(f"worker{len(farm.workers) - 1}", 200) and "refused" in farm.log_tail(
        f"worker{len(farm.workers) - 1}", 200
    )


def test_the_store_is_for_workers_only_and_checks_its_input(farm):
    key = "ab" * 32
    client = httpx.Client(base_url=farm.url, headers={"Authorization": f"Bearer {CLIENT}"})
    worker = httpx.Client(base_url=farm.url, headers={"Authorization": f"Bearer {WORKER}"})
    assert client.put(f"/v1/prepared/{key}", content=b"x").status_code in (401, 403)
    assert client.get(f"/v1/prepared/{key}").status_code in (401, 403)
    assert worker.get(f"/v1/prepared/{key}").status_code == 404
    bad_key = worker.put("/v1/prepared/..%2f..%2fescape", content=b"x")
    assert bad_key.status_code in (404, 422)
    assert worker.put(f"/v1/prepared/{key}", content=b"").status_code == 422
    assert worker.put(f"/v1/prepared/{key}", content=b"blob").status_code == 204
    got = worker.get(f"/v1/prepared/{key}")
    assert got.status_code == 200 and got.content == b"blob"


def test_the_store_evicts_the_least_recently_used_past_its_capacity(tmp_path):
    store = PreparedStore(tmp_path, capacity_bytes=250)

    async def put(key: str, size: int) -> None:
        async def body():
            yield b"x" * size

        await store.put_stream(key, body(), 10_000)

    keys = [f"{i:064x}" for i in range(4)]
    for i, k in enumerate(keys[:3]):
        asyncio.run(put(k, 100))
        time.sleep(0.01)
        if i == 1:
            assert store.get(keys[0]) is not None  # keys[0] used again: keys[1] is now the oldest
            time.sleep(0.01)
    assert store.get(keys[1]) is None and store.get(keys[0]) is not None and store.get(keys[2]) is not None
    asyncio.run(put(keys[3], 200))  # alone nearly the capacity: everything older goes
    assert [k for k in keys if store.get(k) is not None] == [keys[3]]
