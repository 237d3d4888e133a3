"""Every limit an operator configures holds through the HTTP API, and each refusal is a
clear 4xx that names the limit: resolution, spp, spheres, triangles (inline and in
uploaded mesh assets), volume voxels (uploaded grids and raw dims), texture texels
(uploaded images, counted from their headers, then decoded), upload size, scene
size, and jobs queued per client. Nothing refused is stored or queued; a value at the
limit is accepted. Real redis-server and uvicorn, limits set as CLFARM_* variables.
"""

from __future__ import annotations

import io
import json

import httpx
import numpy as np
import pytest
from farm_fixtures import start_farm

LIMITS = {
    "CLFARM_LIMIT_MAX_WIDTH": "64",
    "CLFARM_LIMIT_MAX_HEIGHT": "48",
    "CLFARM_LIMIT_MAX_PIXELS": "2048",
    "CLFARM_LIMIT_MAX_SPP": "64",
    "CLFARM_LIMIT_MAX_SPHERES": "3",
    "CLFARM_LIMIT_MAX_TRIANGLES": "10",
    "CLFARM_LIMIT_MAX_VOLUME_VOXELS": "1000",
    "CLFARM_LIMIT_MAX_TEXTURE_TEXELS": "100",
    "CLFARM_LIMIT_MAX_TASKS": "8",
    "CLFARM_MAX_QUEUED_JOBS_PER_CLIENT": "3",
}
MAX_UPLOAD, MAX_SCENE = 4096, 16384


def obj(triangles: int) -> bytes:
    """An OBJ with this many triangles (a fan)."""
    lines = ["v 0 0 0"] + [f"v {np.cos(a):.4f} {np.sin(a):.4f} 0" for a in np.linspace(0, 3, triangles + 1)]
    lines += [f"f 1 {i + 2} {i + 3}" for i in range(triangles)]
    return ("\n".join(lines) + "\n").encode()


def scene(width=32, height=32, spp=4, spheres=1, shapes=(), volume=None) -> dict:
    d = {
        "name": "limits",
        "camera": {"eye": [0, 0, 4], "target": [0, 0, 0], "fov": 40},
        "film": {"width": width, "height": height, "tile_size": 16},
        "integrator": {"type": "volume" if volume else "path", "spp": spp},
        "shapes": [{"type": "sphere", "center": [i, 0, 0], "radius": 0.4} for i in range(spheres)] + list(shapes),
        "lights": [{"type": "environment", "radiance": [1, 1, 1]}],
    }
    if volume:
        d["volume"] = {
            "bounds": {"min": [-1, -1, -1], "max": [1, 1, 1]},
            "step": 0.05,
            "transfer": {"points": [[0, 0, 0, 0, 0], [1, 1, 1, 1, 0.5]]},
            **volume,
        }
    return d


def npy(shape) -> bytes:
    buf = io.BytesIO()
    np.save(buf, (np.arange(int(np.prod(shape))) % 251).astype(np.uint8).reshape(shape))  # small: under max_upload_bytes
    return buf.getvalue()


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    with start_farm(tmp_path_factory.mktemp("limits"), workers=0, env=LIMITS, max_upload_bytes=MAX_UPLOAD, max_scene_bytes=MAX_SCENE) as f:
        yield f


@pytest.fixture(scope="module")
def http(farm):
    with httpx.Client(base_url=farm.url, timeout=30) as c:
        yield c


def jobs_count(http) -> int:
    return len(http.get("/v1/jobs", params={"limit": 500}).json()["jobs"])


def refused(http, body: dict, status: int, *needles: str) -> list[str]:
    before = jobs_count(http)
    r = http.post("/v1/jobs", json=body)
    assert r.status_code == status, r.text
    messages = " | ".join([r.json()["detail"], *r.json()["errors"]])
    for needle in needles:
        assert needle in messages, (needle, messages)
    assert jobs_count(http) == before, "a refused scene must not become a job"
    return r.json()["errors"]


def accepted(http, body: dict) -> str:
    r = http.post("/v1/jobs", json=body)
    assert r.status_code == 201, r.text
    jid = r.json()["id"]
    assert http.post(f"/v1/jobs/{jid}/cancel").status_code == 200  # it does not count against the queued limit
    return jid


def upload(http, data: bytes) -> str:
    r = http.post("/v1/assets", content=data)
    assert r.status_code == 201, r.text
    return r.json()["sha256"]


def test_resolution(http):
    assert "film.width: 65 exceeds the limit max_width=64" in refused(http, scene(width=65), 422, "max_width=64")
    refused(http, scene(height=49), 422, "film.height", "max_height=48")
    refused(http, scene(width=48, height=48), 422, "film", "48x48 pixels exceeds the limit max_pixels=2048")
    accepted(http, scene(width=64, height=32))


def test_samples_per_pixel(http):
    refused(http, scene(spp=65), 422, "integrator", "spp: 65 exceeds the limit max_spp=64")
    accepted(http, scene(spp=64))


def test_tasks_tiles_times_frames(http):
    """A job's tasks (tiles × frames) each hold Redis memory until the job is deleted (~730 bytes once done): a
    still of 4-px tiles on a 8192² film (4M tasks) or 10000 frames of 1000 tiles would be accepted."""
    refused(http, {**scene(), "film": {"width": 32, "height": 12, "tile_size": 4}}, 422, "film.tile_size: 24 tiles of 4 px")
    animated = {**scene(), "animation": {"start": 1, "end": 3}}  # 4 tiles a frame
    refused(http, animated, 422, "film.tile_size: 4 tiles of 16 px a frame × 3 frame(s) = 12 tasks exceed the limit max_tasks=8")
    accepted(http, {**animated, "animation": {"start": 1, "end": 3, "step": 2}})  # frames 1 and 3: 8 tasks


def test_spheres(http):
    refused(http, scene(spheres=4), 422, "shapes: 4 spheres exceed the limit max_spheres=3")
    accepted(http, scene(spheres=3))


def test_triangles_inline_and_in_uploaded_meshes(http):
    fan = {"type": "mesh", "vertices": [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], "indices": [[0, 1, 2], [0, 2, 3]]}
    refused(http, scene(shapes=[fan] * 6), 422, "shapes: 12 triangles exceed the limit max_triangles=10")
    refused(http, scene(shapes=[fan, {"type": "box"}]), 422, "14 triangles exceed the limit max_triangles=10")
    # An uploaded mesh counts with its triangles, which only the farm (having the asset) knows.
    eight = upload(http, obj(8))
    refused(
        http,
        scene(shapes=[fan, {"type": "mesh", "asset": eight, "format": "obj"}, fan]),
        422,
        "shapes: 12 triangles exceed the limit max_triangles=10",
    )
    eleven = upload(http, obj(11))
    # One mesh past the limit on its own is refused from the OBJ scanner's count, before its arrays are made.
    refused(
        http,
        scene(shapes=[{"type": "mesh", "asset": eleven, "format": "obj"}]),
        422,
        "shapes[1].asset: the faces make 11 triangles, more than the limit max_triangles=10",
    )
    accepted(http, scene(shapes=[{"type": "mesh", "asset": eight, "format": "obj"}, fan]))


def test_volume_voxels(http):
    big = upload(http, npy((10, 10, 11)))
    errors = refused(http, scene(spheres=0, volume={"asset": big, "format": "npy"}), 422, "max_volume_voxels=1000")
    assert any(e.startswith("volume.asset: ") and "1100 voxels" in e for e in errors), errors
    # A raw grid's dims are in the scene: the contract refuses them before any upload is read.
    raw = upload(http, bytes(1100))
    refused(
        http,
        scene(spheres=0, volume={"asset": raw, "format": "raw", "dims": [11, 10, 10], "dtype": "uint8"}),
        422,
        "volume.dims",
        "max_volume_voxels=1000",
    )
    ok = upload(http, npy((10, 10, 10)))
    accepted(http, scene(spheres=0, volume={"asset": ok, "format": "npy"}))


def png(width: int, height: int) -> bytes:
    import OpenImageIO as oiio

    from service.imagefiles import image_bytes

    def write(path):
        out = oiio.ImageOutput.create(path)
        out.open(path, oiio.ImageSpec(width, height, 3, oiio.UINT8))
        out.write_image(np.full((height, width, 3), 128, np.uint8))
        out.close()

    return image_bytes(write, ".png")


def test_texture_texels(http):
    def textured(*shas):
        return scene(
            spheres=0,
            shapes=[
                {"type": "rectangle", "material": {"type": "diffuse", "reflectance": {"type": "image", "asset": sha, "format": "png"}}}
                for sha in shas
            ],
        )

    big = upload(http, png(11, 10))
    errors = refused(http, textured(big), 422, "max_texture_texels=100")
    assert any(e.startswith("materials: the textures' 110 texels exceed") for e in errors), errors
    a, b = upload(http, png(10, 6)), upload(http, png(8, 6))
    refused(http, textured(a, b), 422, "108 texels exceed the limit max_texture_texels=100")  # all textures count
    accepted(http, textured(a, a))  # once each: materials share an image
    refused(http, textured(upload(http, b"not an image")), 422, "shapes[0].material.reflectance.asset: not a readable image")
    ok = upload(http, png(10, 10))
    accepted(http, textured(ok))


def test_upload_size(http):
    r = http.post("/v1/assets", content=b"x" * (MAX_UPLOAD + 1))
    assert r.status_code == 413 and f"limit of {MAX_UPLOAD} bytes (max_upload_bytes)" in r.json()["detail"]

    def stream():  # no Content-Length: the limit holds while the body arrives
        for _ in range(MAX_UPLOAD // 512 + 1):
            yield b"y" * 512

    r = http.post("/v1/assets", content=stream())
    assert r.status_code == 413 and "max_upload_bytes" in r.json()["detail"]
    assert http.post("/v1/assets", content=b"z" * MAX_UPLOAD).status_code == 201


def test_scene_size(http):
    body = json.dumps(scene()).encode()
    padded = body + b" " * (MAX_SCENE + 1 - len(body))
    before = jobs_count(http)
    r = http.post("/v1/jobs", content=padded, headers={"content-type": "application/json"})
    assert r.status_code == 413 and f"limit of {MAX_SCENE} bytes (max_scene_bytes)" in r.json()["detail"]
    assert jobs_count(http) == before
    assert http.post("/v1/jobs", content=padded[:-1], headers={"content-type": "application/json"}).status_code == 201


def test_jobs_queued_per_client(farm, http):
    def submit(client):
        return client.post("/v1/jobs", json=scene(spp=1))

    for j in http.get("/v1/jobs", params={"status": "queued", "limit": 500}).json()["jobs"]:
        http.post(f"/v1/jobs/{j['id']}/cancel")  # start from none queued
    ids = []
    for _ in range(3):
        r = submit(http)
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
    before = jobs_count(http)
    over = submit(http)
    assert over.status_code == 429
    assert over.json()["detail"].startswith("max_queued_jobs_per_client: this client has 3 queued or running jobs, the limit is 3")
    assert over.headers["retry-after"]
    assert jobs_count(http) == before
    # Another client (another source address on a farm without tokens) has its own allowance.
    with httpx.Client(base_url=farm.url, timeout=30, transport=httpx.HTTPTransport(local_address="127.0.0.2")) as other:
        assert submit(other).status_code == 201
    # A finished (here: cancelled) job frees a place; retrying it takes the place again.
    assert http.post(f"/v1/jobs/{ids[0]}/cancel").status_code == 200
    assert submit(http).status_code == 201
    assert http.post(f"/v1/jobs/{ids[0]}/retry").status_code == 200  # retry is not refused, but it counts
    again = submit(http)
    assert again.status_code == 429 and "has 4 queued or running jobs" in again.json()["detail"]


def test_the_default_task_limit_takes_a_4k_shot_of_240_frames_in_32px_tiles():
    """1.94M tasks, an ordinary shot: enqueued in chunks (service/protocol/enqueueing.py), no longer refused."""
    from service.scene import SceneError, validate_scene

    shot = {**scene(), "film": {"width": 3840, "height": 2160, "tile_size": 32}, "animation": {"start": 1, "end": 240}}
    assert validate_scene(json.dumps(shot)).film.tile_size == 32  # 120 × 68 tiles × 240 frames = 1 958 400 tasks
    with pytest.raises(SceneError, match="max_tasks=4000000"):  # 8192² in 4-px tiles: 4.2M
        validate_scene(json.dumps({**scene(), "film": {"width": 8192, "height": 8192, "tile_size": 4}}))
