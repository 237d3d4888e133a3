"""The API killed (-9) mid-upload: an asset's and a prepared BVH's half-written temporary files were left on
disk for good (never served: they are renamed into place only when whole, but never removed either: a farm
whose API crashes now and then filled its disk with them). Now the API's start removes the ones nothing has
written for long (their age read by the filesystem's clock), and keeps one that is being written.

Real redis-server and uvicorn; the uploads are raw sockets that send half of what their Content-Length says.
"""

from __future__ import annotations

import hashlib
import os
import socket
import time
from pathlib import Path

import httpx
from farm_fixtures import farm_factory, tiny_scene  # noqa: F401


def half_upload(farm, method: str, path: str, body: bytes) -> socket.socket:
    s = socket.create_connection((farm.host, farm.port))
    head = f"{method} {path} HTTP/1.1\r\nHost: farm\r\nContent-Type: application/octet-stream\r\nContent-Length: {len(body)}\r\n\r\n"
    s.sendall(head.encode() + body[: len(body) // 2])
    return s


def temporaries(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if p.name.endswith(".tmp")] if folder.is_dir() else []


def wait_for_one(folder: Path, timeout: float = 30.0) -> Path:
    deadline = time.monotonic() + timeout
    while not (found := temporaries(folder)):
        assert time.monotonic() < deadline, f"no upload file appeared in {folder}"
        time.sleep(0.02)
    return found[0]


def age(path: Path, seconds: float) -> None:
    then = path.stat().st_mtime - seconds  # by the file's own (the filesystem's) clock
    os.utime(path, (then, then))


def test_uploads_cut_short_by_a_killed_api_are_removed_at_its_start_and_never_served(farm_factory):  # noqa: F811
    farm = farm_factory(workers=0)
    data = farm.data
    asset, blob = os.urandom(300_000), os.urandom(200_000)
    sha, key = hashlib.sha256(asset).hexdigest(), "ab" * 32
    sockets = [half_upload(farm, "POST", f"/v1/assets?sha256={sha}", asset), half_upload(farm, "PUT", f"/v1/prepared/{key}", blob)]
    cut = [wait_for_one(data / "tmp"), wait_for_one(data / "prepared")]
    farm.api.kill()
    farm.api.wait()
    for s in sockets:
        s.close()
    for path in cut:
        age(path, 3600)
    live = data / "tmp" / ".upload.1.0123abcd.tmp"  # another API's upload, being written now
    live.write_bytes(b"half")
    farm.start_api()
    assert all(not p.exists() for p in cut), [p.name for p in cut if p.exists()]
    assert live.exists()
    assert httpx.get(f"{farm.url}/v1/assets/{sha}").status_code == 404
    assert httpx.get(f"{farm.url}/v1/prepared/{key}").status_code == 404
    # the same uploads, whole, are stored and served byte for byte
    up = httpx.post(f"{farm.url}/v1/assets", params={"sha256": sha}, content=asset, headers={"content-type": "application/octet-stream"})
    assert up.status_code == 201, up.text
    assert httpx.get(f"{farm.url}/v1/assets/{sha}").content == asset
    assert httpx.put(f"{farm.url}/v1/prepared/{key}", content=blob).status_code == 204
    assert httpx.get(f"{farm.url}/v1/prepared/{key}").content == blob


def test_results_cut_short_by_a_killed_api_are_removed_from_the_jobs_folders_at_its_start(farm_factory):  # noqa: F811
    """A frame being written when its API was killed: the recovery loop writes it again, and its temporary (as big as
    the frame) stayed beside it for good. The same for a preview, a sequence's frame, a tile, a photon map. Now the
    API's start removes those nothing has written for long, and keeps one being written and the results themselves."""
    farm = farm_factory(workers=1)
    jid = farm.client.submit(tiny_scene(width=16, height=16, spp=2, seed=3))["id"]
    assert farm.wait_job(jid)["state"] == "done"
    job = farm.data / "jobs" / jid
    farm.api.kill()
    farm.api.wait()
    cut = [job / ".image.exr.4242.0123abcd.tmp.exr", job / ".preview.png.4242.89abcdef.tmp.png"]
    others = (("frames", ".3.exr.4242.00ff00ff.tmp.exr"), ("tiles", ".0.exr.4242.11223344.tmp"), ("photons", ".p0-0.npy.4242.55667788.tmp"))
    for sub, name in others:
        (job / sub).mkdir(exist_ok=True)
        cut.append(job / sub / name)
    for path in cut:
        path.write_bytes(b"half a file")
        age(path, 3600)
    live = job / ".image.exr.4243.deadbeef.tmp.exr"  # another API's, being written now
    live.write_bytes(b"half")
    kept = sorted(p.name for p in job.iterdir() if not p.name.startswith("."))
    farm.start_api()
    deadline = time.monotonic() + 30
    while any(p.exists() for p in cut):
        assert time.monotonic() < deadline, [p.name for p in cut if p.exists()]
        time.sleep(0.05)
    assert live.exists()
    assert sorted(p.name for p in job.iterdir() if not p.name.startswith(".")) == kept and "image.exr" in kept
    assert httpx.get(f"{farm.url}/v1/jobs/{jid}/image.exr").status_code == 200
