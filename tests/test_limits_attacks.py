"""Resource-exhaustion attacks on a real API (real redis-server and uvicorn, `api_farm`): what a small
upload or request can make the API hold. Each is refused early or bounded; the API's peak RSS
(/proc/PID/status VmHWM) is the measure, read before and after the request.
"""

from __future__ import annotations

import gzip
import json
import struct
import subprocess
import sys

import httpx
import pytest
from farm_fixtures import REPO, start_farm, tiny_scene
from gltf_builder import quad_builder

from bench.asset_memory import zero_png  # (an 8-bit PNG of zeros of any size, a few hundred KB)

TRANSFER = {"points": [[0, 1, 1, 1, 0], [1, 1, 1, 1, 0.5]]}


@pytest.fixture(scope="module")
def api_farm(tmp_path_factory):
    """Redis and the API, no workers; max_triangles 10^6, so an OBJ of a few MB can pass it."""
    with start_farm(tmp_path_factory.mktemp("attacks"), workers=0, env={"CLFARM_LIMIT_MAX_TRIANGLES": "1000000"}) as farm:
        yield farm


@pytest.fixture(scope="module")
def http(api_farm):
    with httpx.Client(base_url=api_farm.url, timeout=120) as c:
        yield c


def peak_rss_mib(pid: int) -> float:
    """The process's peak resident set so far (VmHWM), MiB."""
    with open(f"/proc/{pid}/status") as f:
        line = next(line for line in f if line.startswith("VmHWM:"))
    return int(line.split()[1]) / 1024


def test_checking_a_png_of_zeros_within_max_texture_texels_does_not_hold_its_decode(api_farm, http):
    # 4096² texels: 192 MiB as float RGB. The check once decoded it whole (and copied it): ~2.5×
    # that in the API for a 50 KB upload, per submission and per concurrent request.
    png = zero_png(4096, 4096)
    assert len(png) < 200_000
    r = http.post("/v1/assets", content=png)
    assert r.status_code == 201, r.text
    scene = tiny_scene(name="zero-png")
    scene["materials"]["red"] = {"type": "diffuse", "reflectance": {"type": "image", "asset": r.json()["sha256"], "format": "png"}}
    before = peak_rss_mib(api_farm.api.pid)
    r = http.post("/v1/jobs", json=scene)
    assert r.status_code == 201, r.text  # a valid image: accepted
    grew = peak_rss_mib(api_farm.api.pid) - before
    assert grew < 96, f"the API's peak RSS grew {grew:.0f} MiB checking a 4096x4096 PNG"


def test_checking_a_gzip_nrrd_of_zeros_within_max_volume_voxels_holds_the_grid_once(api_farm, http):
    # 256³ uint8 zeros: 16 MiB inflated from a 16 KB upload. The check once held the inflated
    # bytes twice, a copy per reader (slice, BytesIO, pynrrd) and the float32 grid (4×): +59 MiB here, now +11.
    head = b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 256 256 256\nendian: little\nencoding: gzip\n\n"
    r = http.post("/v1/assets", content=head + gzip.compress(b"\0" * 256**3, 6))
    assert r.status_code == 201, r.text
    scene = tiny_scene(name="zero-grid")
    scene["integrator"] = {"type": "volume", "spp": 1}
    scene["volume"] = {"asset": r.json()["sha256"], "format": "nrrd", "step": 0.05, "transfer": TRANSFER}
    before = peak_rss_mib(api_farm.api.pid)
    r = http.post("/v1/jobs", json=scene)
    assert r.status_code == 201, r.text
    grew = peak_rss_mib(api_farm.api.pid) - before
    assert grew < 32, f"the API's peak RSS grew {grew:.0f} MiB checking a 256³ uint8 grid (16 MiB)"


def test_a_gzip_nrrd_that_inflates_short_of_its_sizes_is_refused(http):
    head = b"NRRD0004\ntype: float\ndimension: 3\nsizes: 5 4 3\nendian: big\nencoding: gzip\n\n"
    r = http.post("/v1/assets", content=head + gzip.compress(b"\0" * 236))  # 240 needed
    sha = r.json()["sha256"]
    scene = tiny_scene(name="short-grid")
    scene["integrator"] = {"type": "volume", "spp": 1}
    scene["volume"] = {"asset": sha, "format": "nrrd", "step": 0.05, "transfer": TRANSFER}
    r = http.post("/v1/jobs", json=scene)
    assert r.status_code == 422, r.text
    assert any(e.startswith("volume.asset:") and "240" in e for e in r.json()["errors"]), r.json()


def test_a_transform_of_many_steps_is_refused_naming_its_bound(http):
    # 10^6 steps of scale 1 (15 MB of JSON) were accepted after 97 s and 3.5 GiB in the API.
    scene = tiny_scene(name="steps")
    scene["shapes"][0]["transform"] = [{"scale": 1.0}] * 5000
    r = http.post("/v1/jobs", json=scene)
    assert r.status_code == 422, r.text
    assert any(e.startswith("shapes[0].transform:") and "at most 1024" in e for e in r.json()["errors"]), r.json()


def test_too_many_materials_are_refused_and_an_unknown_one_lists_a_few(api_farm):
    # 10^6 materials took 50 s and 3 GiB to refuse, with an error listing every name (MBs).
    with httpx.Client(base_url=api_farm.url, timeout=120) as http:
        scene = tiny_scene(name="mats")
        scene["materials"] = {f"m{i}": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5]} for i in range(101)}
        scene["shapes"][0]["material"] = "nope"
        r = http.post("/v1/jobs", json=scene)
        assert r.status_code == 422, r.text
        (error,) = [e for e in r.json()["errors"] if e.startswith("shapes[0].material:")]
        assert "(101 in all)" in error and len(error) < 400, error
        many = tiny_scene(name="many-mats")
        many["materials"] = {f"m{i}": {"type": "diffuse"} for i in range(100_001)}
        r = http.post("/v1/jobs", json=many)
        assert r.status_code == 422, r.text
        assert r.json()["errors"] == ["materials: 100001 materials exceed the limit max_materials=100000"], r.json()


def test_an_obj_beyond_max_triangles_is_refused_from_its_count(api_farm, http):
    # One face line of 3×10^6 corners (18 MB): 3×10^6 - 2 triangles, past this farm's 10^6. The check
    # once parsed and fan-triangulated it (arrays of ~40× the file) before the count refused it.
    obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf " + b"1 2 3 " * 1_000_000 + b"\n"
    with httpx.Client(base_url=api_farm.url, timeout=120) as client:
        r = client.post("/v1/assets", content=obj)
        assert r.status_code == 201, r.text
        scene = tiny_scene(name="fan")
        scene["shapes"].append({"type": "mesh", "asset": r.json()["sha256"], "format": "obj"})
        before = peak_rss_mib(api_farm.api.pid)
        r = client.post("/v1/jobs", json=scene)
        grew = peak_rss_mib(api_farm.api.pid) - before
    assert r.status_code == 422, r.text
    assert any(e.startswith("shapes[3].asset:") and "max_triangles=" in e for e in r.json()["errors"]), r.json()
    assert grew < 64, f"the API's peak RSS grew {grew:.0f} MiB refusing an 18 MB OBJ"


def import_gltf(http, body: bytes, name: str) -> httpx.Response:
    """The answer to an import of the glTF ``body`` (uploaded as an asset first), a 422 here."""
    r = http.post("/v1/assets", content=body)
    assert r.status_code == 201, r.text
    r = http.post("/v1/jobs", json={"import": {"format": "gltf", "asset": r.json()["sha256"], "name": name}})
    assert r.status_code == 422, r.text
    return r


def test_a_gltf_of_many_nodes_is_read_without_pygltflib_decoding_each(http):
    # A chain of 3×10^4 nodes (0.6 MB): pygltflib's dataclass decoding (~2 ms a node) held an API
    # thread ~60 s before the node walk refused it at depth 128; json.loads reads it at once.
    doc = quad_builder().doc([0])
    doc["nodes"] = [{"children": [i + 1]} for i in range(30_000)] + [{"mesh": 0}]
    body = json.dumps(doc).encode()
    r = import_gltf(http, body, "chain.gltf")
    assert r.json()["errors"] == ["nodes[129]: the node tree is deeper than 128 levels"], r.json()
    # (what made it slow, checked without a clock: the importer's parse never loads pygltflib)
    code = "import sys; from service.importers import gltf; gltf.parse(sys.stdin.buffer.read(), 'c'); print('pygltflib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], input=body, capture_output=True, check=True, cwd=REPO).stdout
    assert out.strip() == b"False", out


def test_a_glb_chunk_that_runs_past_the_file_is_refused_naming_the_chunk(http):
    body = json.dumps(quad_builder().doc([0])).encode()
    glb = b"glTF" + struct.pack("<II", 2, 12 + 8 + len(body)) + struct.pack("<II", len(body) + 100, 0x4E4F534A) + body
    r = http.post("/v1/assets", content=glb)
    r = http.post("/v1/jobs", json={"import": {"format": "gltf", "asset": r.json()["sha256"], "name": "cut.glb"}})
    assert r.status_code == 422, r.text
    assert any("runs past the file's end" in e for e in r.json()["errors"]), r.json()


LOAD_TEXTURE = """
import resource, sys
from pathlib import Path
from service.scene.texturefile import load_texture
load_texture(Path(sys.argv[1]), "png", "auto")
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024)
"""


def test_a_worker_loads_an_srgb_texture_without_whole_image_temporaries(tmp_path):
    # What a worker's load_texture peaks at (a child process each, ru_maxrss) over a 16² image's:
    # a 2048² sRGB PNG is 48 MiB as float RGB; the clip's copy, the mask and srgb_to_linear's two
    # branches took 4.25× that (an 8000² image took a worker to 4 GiB), in place by bands 2×.
    peaks = []
    for side in (16, 2048):
        path = tmp_path / f"zeros{side}.png"
        path.write_bytes(zero_png(side, side))
        out = subprocess.run([sys.executable, "-c", LOAD_TEXTURE, str(path)], capture_output=True, text=True, cwd=REPO, check=True)
        peaks.append(int(out.stdout.split()[-1]))
    image_mib = 2048 * 2048 * 3 * 4 / 2**20
    assert peaks[1] - peaks[0] < 2.6 * image_mib, f"load_texture peaked {peaks[1] - peaks[0]} MiB over the baseline for {image_mib:.0f} MiB"


def test_a_gltf_instancing_past_max_shapes_is_refused_before_the_node_walk(http):
    # 2×10^5 nodes drawing one quad (4 MB): the node walk's matrices and _plan's accessor checks
    # (~0.2 ms a node) ran 35 s before the max_shapes refusal; the instance count comes first.
    doc = quad_builder().doc([0])
    doc["nodes"] = [{"mesh": 0} for _ in range(200_000)]
    doc["scenes"] = [{"nodes": list(range(200_000))}]
    r = import_gltf(http, json.dumps(doc).encode(), "crowd.gltf")
    assert r.json()["errors"] == ["nodes: the scene's primitives (all instances) exceed the limit max_shapes=100000"], r.json()
