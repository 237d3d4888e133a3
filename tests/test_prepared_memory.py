"""A prepared BVH costs its own size once (worker/bvh/prepared.py, worker/bvh_sharing.py,
worker/zero_copy.py, the API client's prepared-BVH calls):

* a blob read into an aligned buffer becomes the BVH where it lies: its arrays are aligned
  views of the blob (no copy), and the device buffers are made over them (no copy either);
* its checks go through the leaves a chunk at a time: the memory they allocate is a small
  part of the blob, and a bad packet in the last chunk is still refused;
* a built BVH is aligned on its thread and stored from its arrays; the next preparation of
  the same geometry fetches it;
* the API client streams a blob into an aligned buffer (a truncated body is retried) and
  sends one as its pieces with a Content-Length, not chunked and not joined;
* a SceneRenderer that fetches its BVH allocates at most 1.6x its device buffers on the way
  (tracemalloc: numpy's and Python's allocations; 2.05x before these changes).
"""

from __future__ import annotations

import threading
import time
import tracemalloc
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from bench.meshes import rock_mesh, write_ply
from service.scene import validate_scene
from worker.api_client import ApiClient
from worker.assets import AssetSource
from worker.bvh import prepared
from worker.bvh.build import build_bvh
from worker.bvh_sharing import DirectoryBvhShare, SharingStats, build_or_fetch
from worker.render import SceneRenderer
from worker.zero_copy import is_aligned


def _triangles(n: int, seed: int = 2) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (rng.random((n, 1, 3)) * 10 + rng.normal(0, 0.05, (n, 3, 3))).astype(np.float32)


@pytest.fixture(scope="module")
def built():
    tris = _triangles(20000)
    sph = np.zeros((0, 4), np.float32)
    return tris, sph, build_bvh(tris, sph)


def _stored(share: DirectoryBvhShare, key: str, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while share.store_.get(key) is None:
        assert time.monotonic() < deadline, "the built BVH was not stored"
        time.sleep(0.02)


def test_a_fetched_blob_becomes_the_bvh_where_it_lies(built, tmp_path):
    tris, sph, bvh = built
    share = DirectoryBvhShare(tmp_path, 1 << 30)
    share.store("ab" * 32, prepared.to_parts(bvh))
    blob = share.fetch("ab" * 32)
    assert blob is not None and blob == prepared.to_bytes(bvh)
    back = prepared.from_bytes(blob, tris, sph)
    whole = np.frombuffer(blob, np.uint8)
    for mine, theirs in ((back.nodes, bvh.nodes), (back.prims, bvh.prims)):
        assert np.shares_memory(mine, whole) and is_aligned(mine), "a view of the blob, aligned for the device"
        assert np.array_equal(mine.view(np.uint32), theirs.view(np.uint32))


def test_the_checks_allocate_a_chunk_not_the_blob(built, monkeypatch):
    tris, sph, bvh = built
    blob = prepared.to_bytes(bvh)
    monkeypatch.setattr(prepared, "_CHECK_LEAVES", 8)
    prepared.from_bytes(blob, tris, sph)  # (the first call's one-time costs: the JSON decoder's)
    tracemalloc.start()
    try:
        prepared.from_bytes(blob, tris, sph)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 0.2 * len(blob), f"{peak} bytes allocated to check a blob of {len(blob)}"
    bad = bytearray(blob)
    bad[-40:-36] = np.float32(1e6).tobytes()  # in the last packet (rows 0-8 are vertices, 9 the ids)
    bad_rows = np.frombuffer(bytes(bad), np.float32)[-10 * 8 :].reshape(10, 8)
    assert bad_rows[8, 6] == np.float32(1e6)  # (the harness: e2.z of lane 6 of the last packet)
    with pytest.raises(ValueError, match="not this geometry"):
        prepared.from_bytes(bytes(bad), tris, sph)


def test_a_built_bvh_is_stored_aligned_and_the_next_one_fetched(tmp_path, device):
    tris = _triangles(3000, seed=5)
    sph, pairs = np.zeros((0, 4), np.float32), np.zeros((0, 2), np.int32)
    share, stats = DirectoryBvhShare(tmp_path, 1 << 30), SharingStats()
    first = build_or_fetch(tris, sph, pairs, share, stats)
    assert is_aligned(first.bvh.nodes) and is_aligned(first.bvh.prims), "aligned on the build thread"
    _stored(share, prepared.geometry_key(tris, sph, pairs))
    second = build_or_fetch(tris, sph, pairs, share, stats)
    assert (stats.built, stats.fetched, stats.refused) == (1, 1, 0)
    assert np.array_equal(second.bvh.prims.view(np.uint32), first.bvh.prims.view(np.uint32))
    prims = second.bvh.prims
    uploaded = second.upload(device, drop_host=True)
    assert uploaded.prims.host_array is prims, "the device buffer is made over the fetched array itself"


class _Server:
    """GET /v1/prepared/good: ``blob``; the first GET of /v1/prepared/flaky: a body cut short
    (the connection closed), then ``blob``; anything else 404. PUT: the body and headers kept."""

    def __init__(self, blob: bytes):
        self.blob, self.flaky_gets, self.put = blob, 0, None
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def do_GET(self) -> None:
                name = self.path.rsplit("/", 1)[-1]
                if name not in ("good", "flaky"):
                    self.send_response(404)
                    self.send_header("content-length", "2")
                    self.end_headers()
                    self.wfile.write(b"{}")
                    return
                short = name == "flaky" and server.flaky_gets == 0
                server.flaky_gets += name == "flaky"
                self.send_response(200)
                self.send_header("content-type", "application/octet-stream")
                self.send_header("content-length", str(len(server.blob)))
                self.end_headers()
                self.wfile.write(server.blob[: len(server.blob) // 2] if short else server.blob)
                if short:
                    self.close_connection = True

            def do_PUT(self) -> None:
                size = int(self.headers["content-length"])
                server.put = (dict(self.headers), self.rfile.read(size))
                self.send_response(204)
                self.end_headers()

            def log_message(self, *args) -> None:
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()


@pytest.fixture
def api(built, tmp_path) -> Iterator[tuple[_Server, ApiClient]]:
    server = _Server(prepared.to_bytes(built[2]))
    client = ApiClient(server.url, None, tmp_path / "cache", backoff_max=0.1, timeout=10)
    yield server, client
    client.close()
    server.httpd.shutdown()
    server.httpd.server_close()


def test_the_api_client_streams_a_blob_into_an_aligned_buffer(api, built):
    server, client = api
    got = client.prepared("good", lambda: True)
    assert got is not None and bytes(got) == server.blob
    assert np.frombuffer(got, np.uint8).ctypes.data % 128 == 0
    assert is_aligned(prepared.from_bytes(got, built[0], built[1]).prims)
    assert client.prepared("missing", lambda: True) is None
    again = client.prepared("flaky", lambda: True)  # the body cut short: retried
    assert again is not None and bytes(again) == server.blob and server.flaky_gets == 2


def test_the_api_client_refuses_a_blob_over_its_limit_unread(api):
    # an answer announcing more than max_prepared_bytes gets no buffer of that size: None (built here)
    server, client = api
    assert client.prepared("good", lambda: True, max_bytes=len(server.blob) - 1) is None
    got = client.prepared("good", lambda: True, max_bytes=len(server.blob))
    assert got is not None and bytes(got) == server.blob


def test_the_api_client_sends_a_blob_as_its_pieces(api, built):
    server, client = api
    parts = prepared.to_parts(built[2])
    client.put_prepared("k" * 64, parts, lambda: True)
    headers, body = server.put
    assert body == b"".join(parts) and int(headers["content-length"]) == len(body)
    assert "transfer-encoding" not in {k.lower() for k in headers}


def test_a_scene_that_fetches_its_bvh_allocates_at_most_1_6x_its_buffers(tmp_path):
    v, f = rock_mesh(100000, (0.0, 0.0, 0.0), 1.0, np.random.default_rng(3))
    write_ply(tmp_path / "rock.ply", v, f)
    d = {
        "camera": {"type": "perspective", "eye": [0, 0, 4], "target": [0, 0, 0], "fov": 40},
        "film": {"width": 16, "height": 16},
        "integrator": {"type": "path", "spp": 1},
        "shapes": [{"type": "mesh", "file": "rock.ply"}, {"type": "sphere", "center": [0, 3, 0], "radius": 0.5, "emission": [4, 4, 4]}],
    }
    scene, assets = validate_scene(d), AssetSource(base_dir=tmp_path)
    share, stats = DirectoryBvhShare(tmp_path / "prepared", 1 << 30), SharingStats()
    first = SceneRenderer(scene, assets, bvh_share=share, bvh_stats=stats)  # builds it, stores it in the background
    cs = first.compiled
    _stored(share, prepared.geometry_key(cs.triangles, cs.spheres, cs.parallelograms))
    del first, cs
    SceneRenderer(scene, assets, bvh_share=share, bvh_stats=stats)  # a fetch's one-time costs (the JSON decoder's)
    tracemalloc.start()
    try:
        renderer = SceneRenderer(scene, assets, bvh_share=share, bvh_stats=stats)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert (stats.built, stats.fetched) == (1, 2), "the later preparations fetched the BVH"
    assert peak <= 1.6 * renderer.device_bytes(), f"{peak / renderer.device_bytes():.2f}x the device buffers"
