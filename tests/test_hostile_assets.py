"""Hostile and invalid assets are refused by the API (422 naming the field) and by the loaders a worker uses.

An NRRD header that names another file (``data file:``, any spelling, the LIST
form) is never followed; a decompression bomb stops at ``prod(sizes) ×
itemsize`` with a few megabytes in use; a .npy shorter than its header, an
object dtype, an unknown NRRD encoding, a truncated PNG or JPEG and a mesh
vertex at 1e308 are all refused at submit, so none reaches a worker.
Real redis-server and uvicorn (`api_farm`), real files.
"""

from __future__ import annotations

import bz2
import gzip
import io
import json
import tracemalloc

import httpx
import numpy as np
import pytest
from farm_fixtures import api_farm, tiny_scene  # noqa: F401

from service.scene.bounded_read import Corrupt, TooLarge, inflate
from service.scene.meshfile import MeshFileError, load_mesh
from service.scene.volume import Volume
from service.scene.volumefile import VolumeFileError, load_grid

TRANSFER = {"points": [[0, 1, 1, 1, 0], [1, 1, 1, 1, 0.5]]}


@pytest.fixture(scope="module")
def http(api_farm):
    with httpx.Client(base_url=api_farm.url, timeout=60) as c:
        yield c


def upload(http, data: bytes) -> str:
    r = http.post("/v1/assets", content=data)
    assert r.status_code in (200, 201), r.text
    return r.json()["sha256"]


def refused(http, scene: dict, field: str, needle: str) -> str:
    r = http.post("/v1/jobs", json=scene)
    assert r.status_code == 422, r.text
    hits = [e for e in r.json()["errors"] if e.startswith(field + ":") and needle in e]
    assert hits, r.json()["errors"]
    return hits[0]


def volume_scene(sha: str, fmt: str) -> dict:
    d = tiny_scene()
    d["integrator"] = {"type": "volume", "spp": 1}
    d["volume"] = {"asset": sha, "format": fmt, "step": 0.05, "transfer": TRANSFER}
    return d


def nrrd_bytes(fields: str, data: bytes = b"", sizes: str = "2 2 2", kind: str = "uint8", encoding: str = "raw") -> bytes:
    head = f"NRRD0004\ntype: {kind}\ndimension: 3\nsizes: {sizes}\nendian: little\nencoding: {encoding}\n{fields}\n"
    return head.encode() + data


def npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=True)
    return buf.getvalue()


VOLUME = Volume.model_validate({"asset": "0" * 64, "format": "nrrd", "transfer": TRANSFER, "step": 0.1})
NPY_VOLUME = Volume.model_validate({"asset": "0" * 64, "format": "npy", "transfer": TRANSFER, "step": 0.1})


# -- 1. NRRD detached data files ---------------------------------------------------------------

DETACHED = ["data file: {path}", "datafile: {path}", "DATA FILE: {path}", "DataFile:= {path}", "data file: LIST\n{path}"]


@pytest.mark.parametrize("line", DETACHED)
def test_an_nrrd_header_naming_a_data_file_is_refused_by_the_loader(tmp_path, line):
    secret = tmp_path / "secret.raw"
    secret.write_bytes(bytes(range(8)))  # exactly the 2x2x2 uint8 grid the header asks for: old code rendered it
    data = nrrd_bytes(line.format(path=secret) + "\n")
    with pytest.raises(VolumeFileError, match="detached data file"):
        load_grid(data, VOLUME)


@pytest.mark.parametrize("line", DETACHED)
def test_an_nrrd_header_naming_a_data_file_is_refused_at_submit(http, line):
    sha = upload(http, nrrd_bytes(line.format(path="/etc/hostname") + "\n"))
    msg = refused(http, volume_scene(sha, "nrrd"), "volume.asset", "detached data file")
    assert "/etc/hostname" not in msg


# -- 2. decompression bombs --------------------------------------------------------------------


def test_inflate_stops_at_its_bound_and_refuses_truncated_streams():
    payload = np.arange(300_000, dtype=np.uint32).tobytes()
    for codec, compress in (("gzip", gzip.compress), ("bzip2", bz2.compress)):
        packed = compress(payload)
        assert inflate(packed, codec, len(payload)) == payload
        with pytest.raises(TooLarge):
            inflate(packed, codec, len(payload) - 1)
        with pytest.raises(Corrupt):
            inflate(packed[: len(packed) // 2], codec, len(payload))


@pytest.mark.parametrize("encoding, compress", [("gzip", gzip.compress), ("bzip2", bz2.compress)])
def test_a_compressed_nrrd_bomb_is_refused_within_its_bound(encoding, compress):
    bomb = nrrd_bytes("", compress(bytes(64 * 1024 * 1024)), sizes="8 8 8", encoding=encoding)
    tracemalloc.start()
    try:
        with pytest.raises(VolumeFileError, match="inflates to more than 512 bytes"):
            load_grid(bomb, VOLUME)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 8 * 1024 * 1024, peak  # the old reader inflated all 64 MiB


@pytest.mark.parametrize("encoding, compress", [("gzip", gzip.compress), ("bzip2", bz2.compress)])
def test_a_good_compressed_nrrd_still_reads(encoding, compress):
    g = np.random.default_rng(1).random((3, 4, 5)).astype(np.float32)
    data = nrrd_bytes("", compress(g.tobytes()), sizes="5 4 3", kind="float", encoding=encoding)
    np.testing.assert_array_equal(load_grid(data, VOLUME), g)


def test_a_bzip2_nrrd_bomb_is_refused_at_submit(http):
    sha = upload(http, nrrd_bytes("", bz2.compress(bytes(256 * 1024 * 1024)), sizes="8 8 8", encoding="bzip2"))
    refused(http, volume_scene(sha, "nrrd"), "volume.asset", "inflates to more than 512 bytes")


# -- 7. invalid grids, images and meshes never reach a worker ----------------------------------


def test_a_npy_shorter_than_its_header_is_refused(http):
    full = npy(np.zeros((4, 4, 4), np.float32))
    with pytest.raises(VolumeFileError, match="needs 256"):
        load_grid(full[:-10], NPY_VOLUME)
    refused(http, volume_scene(upload(http, full[:-10]), "npy"), "volume.asset", "needs 256")


def test_an_object_dtype_npy_is_refused_at_submit(http):
    objects = np.empty((2, 2, 2), dtype=object)
    objects[...] = 1.0
    refused(http, volume_scene(upload(http, npy(objects)), "npy"), "volume.asset", "needs real numbers")


def test_an_unknown_nrrd_encoding_is_refused_at_submit(http):
    sha = upload(http, nrrd_bytes("", b"0001020304050607", encoding="hex"))
    refused(http, volume_scene(sha, "nrrd"), "volume.asset", "encoding 'hex' is not supported")


def image_bytes_of(suffix: str) -> bytes:
    import OpenImageIO as oiio

    from service.imagefiles import image_bytes

    def write(path):
        out = oiio.ImageOutput.create(path)
        out.open(path, oiio.ImageSpec(32, 32, 3, oiio.UINT8))
        out.write_image((np.random.default_rng(2).random((32, 32, 3)) * 255).astype(np.uint8))
        out.close()

    return image_bytes(write, suffix)


def textured_scene(sha: str, fmt: str) -> dict:
    d = tiny_scene()
    d["materials"]["red"] = {"type": "diffuse", "reflectance": {"type": "image", "asset": sha, "format": fmt}}
    return d


@pytest.mark.parametrize("fmt", ["png", "jpg"])
def test_a_truncated_image_is_refused_at_submit(http, fmt):
    data = image_bytes_of("." + fmt)
    good = http.post("/v1/jobs", json=textured_scene(upload(http, data), fmt))
    assert good.status_code == 201, good.text
    http.delete(f"/v1/jobs/{good.json()['id']}")
    cut = upload(http, data[: len(data) * 2 // 3])  # the header is whole; the pixels are not
    refused(http, textured_scene(cut, fmt), "materials.red.reflectance.asset", "truncated or corrupt")


def mesh_scene(sha: str, fmt: str = "obj") -> dict:
    d = tiny_scene()
    d["shapes"].append({"type": "mesh", "asset": sha, "format": fmt})
    return d


def test_a_mesh_vertex_beyond_max_coordinate_is_refused(http):
    far = b"v 1e308 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n"
    with pytest.raises(MeshFileError, match="max_coordinate"):
        load_mesh(far, "obj", max_coordinate=1e6)
    refused(http, mesh_scene(upload(http, far)), "shapes[3].asset", "max_coordinate=1000000")


def test_a_ply_whose_header_claims_more_than_it_holds_is_refused(http):
    head = (
        "ply\nformat binary_little_endian 1.0\nelement vertex 200000000\nproperty float x\nproperty float y\n"
        "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    refused(http, mesh_scene(upload(http, head.encode() + bytes(64)), "ply"), "shapes[3].asset", "PLY")


def test_a_npy_header_longer_than_numpy_reads_is_refused_before_it_is_parsed():
    header = ("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 2, 2), }" + " " * 60_000 + "\n").encode()
    data = b"\x93NUMPY\x02\x00" + len(header).to_bytes(4, "little") + header + bytes(32)
    with pytest.raises(VolumeFileError, match="header is 60"):
        load_grid(data, NPY_VOLUME)


def test_vertex_colours_a_ply_lacks_are_refused_at_submit(http):
    head = (
        "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    body = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "<f4").tobytes() + bytes([3]) + np.array([0, 1, 2], "<i4").tobytes()
    d = mesh_scene(upload(http, head.encode() + body), "ply")
    d["shapes"][3]["vertex_colors"] = True
    refused(http, d, "shapes[3].vertex_colors", "no vertex colours")


ASCII_PLY = (
    "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
    "element face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n{face}\n"
)


def test_an_ascii_ply_face_claiming_more_corners_than_it_gives_is_refused(http, tmp_path):
    path = tmp_path / "liar.ply"
    path.write_text(ASCII_PLY.format(face="255 0 1 2"))
    with pytest.raises(MeshFileError, match=r"liar\.ply: .*face 1 claims 255 corners but its line gives 3"):
        load_mesh(path, "ply")
    assert len(load_mesh(ASCII_PLY.format(face="3 2 1 0").encode(), "ply").faces) == 2  # honest lines still read
    bad = upload(http, ASCII_PLY.format(face="255 0 1 2").encode())
    refused(http, mesh_scene(bad, "ply"), "shapes[3].asset", "face 1 claims 255 corners")
    from inprocess_cli import clfarm_in_process

    scene = tiny_scene()
    scene["shapes"].append({"type": "mesh", "file": "liar.ply", "format": "ply"})
    (tmp_path / "s.json").write_text(json.dumps(scene))
    r = clfarm_in_process("render", tmp_path / "s.json", "-o", tmp_path / "o.exr", "--in-process")
    assert r.exit_code == 2 and "liar.ply: cannot parse PLY mesh: face 1 claims 255" in " ".join(r.output.split()), r.output
