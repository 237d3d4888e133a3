"""The preparation's faster passes give what the plain ones give: two-thread row halves, the
mapped prepared-BVH file, the key's two-half hash, the joined constant rows and gathered corners,
the geometric normals in C, the bounds made on first use."""

from __future__ import annotations

import hashlib
import json
import threading

import numpy as np
import pytest

from worker import scene_compile
from worker.bvh import prepared
from worker.geometry import GeometryBuffers, geometry_bounds
from worker.row_halves import MIN_ROWS, in_halves
from worker.scene_compile import Corners, Rows, _joined, face_corners, triangle_normals_numpy
from worker.zero_copy import ALIGN, map_file


def test_in_halves_covers_every_row_once_on_two_threads():
    seen = np.zeros(MIN_ROWS + 3, np.int32)
    threads = set()

    def work(rows: slice) -> None:
        threads.add(threading.current_thread().name)
        seen[rows] += 1

    in_halves(len(seen), work)
    assert np.all(seen == 1)
    assert len(threads) == 2  # a big array: the helper's half and the caller's
    small = np.zeros(10, np.int32)
    in_halves(len(small), lambda rows: small.__setitem__(rows, small[rows] + 1))
    assert np.all(small == 1)


def test_in_halves_raises_the_first_halfs_error_after_both_end():
    done = []

    def work(rows: slice) -> None:
        if rows.start == 0:
            raise ValueError("first half")
        done.append(rows)

    with pytest.raises(ValueError, match="first half"):
        in_halves(MIN_ROWS, work)
    assert done == [slice(MIN_ROWS // 2, MIN_ROWS)]


def test_map_file_gives_the_files_bytes_aligned_and_read_only(tmp_path):
    data = np.random.default_rng(1).integers(0, 256, 10_000, np.uint8).tobytes()
    (tmp_path / "blob").write_bytes(data)
    view = map_file(tmp_path / "blob")
    assert bytes(view) == data
    assert view.readonly
    assert np.frombuffer(view, np.uint8).ctypes.data % ALIGN == 0
    (tmp_path / "empty").write_bytes(b"")
    assert bytes(map_file(tmp_path / "empty")) == b""


def _reference_key(tris, sph, pairs) -> str:
    """geometry_key by its definition, one thread: each array's two halves' sha256 digests."""
    h = hashlib.sha256(f"key {prepared.KEY_FORMAT}\n{prepared.BUILDER_VERSION}\n{json.dumps({})}\n".encode())
    for name, a in (("triangles", tris), ("spheres", sph), ("pairs", pairs)):
        h.update(f"{name} {a.shape}\n".encode())
        raw = a.tobytes()
        h.update(hashlib.sha256(raw[: len(raw) // 2]).digest() + hashlib.sha256(raw[len(raw) // 2 :]).digest())
    return h.hexdigest()


@pytest.mark.parametrize("n", [5, 40_000])  # below and past the two-thread size (1 MiB)
def test_the_key_is_the_hash_of_each_arrays_half_digests(n):
    rng = np.random.default_rng(n)
    tris = rng.random((n, 3, 3), np.float32)
    sph = rng.random((3, 4), np.float32)
    pairs = np.zeros((0, 2), np.int32)
    assert prepared.geometry_key(tris, sph, pairs) == _reference_key(tris, sph, pairs)
    flipped = tris.copy()
    flipped[n // 2, 0, 0] += 1.0  # a change in the second half
    assert prepared.geometry_key(flipped, sph, pairs) != prepared.geometry_key(tris, sph, pairs)


def test_joined_rows_of_one_value_equal_the_concatenated_arrays():
    a = np.arange(8, dtype=np.int32).reshape(2, 4)
    chunks = [a, Rows(3, (7, -1, 2, 5)), 2, Rows(1, 9)]
    got = _joined(chunks, (4,), np.int32)
    expected = np.concatenate([a, np.tile([7, -1, 2, 5], (3, 1)), np.zeros((2, 4), np.int32), np.full((1, 4), 9)])
    assert np.array_equal(got, expected) and got.dtype == np.int32
    assert chunks == []


def test_joined_corners_are_the_gathered_corners_in_place():
    rng = np.random.default_rng(3)
    rows = rng.random((MIN_ROWS // 4, 3), np.float32)  # (the gather in two halves past MIN_ROWS faces)
    faces = rng.integers(0, len(rows), (MIN_ROWS + 5, 3))
    small = rng.random((2, 3, 3), np.float32)
    chunks = [small, Corners(rows, faces), Corners(rows, faces[:7])]
    got = _joined(chunks, (3, 3), np.float32)
    assert got.tobytes() == np.concatenate([small, rows[faces], rows[faces[:7]]]).tobytes()
    assert chunks == []
    lone = _joined([Corners(rows, faces)], (3, 3), np.float32)
    assert lone.tobytes() == face_corners(rows, faces, aligned=True).tobytes()
    with pytest.raises(IndexError, match="out of bounds"):
        _joined([small, Corners(rows, faces + len(rows))], (3, 3), np.float32)


@pytest.mark.skipif(scene_compile._triangle_normals is None, reason="worker/_triangle_normals.c is not built")
def test_the_geometric_normals_in_c_are_numpys_bits():
    rng = np.random.default_rng(4)
    tris = rng.standard_normal((50_000, 3, 3)).astype(np.float32)
    tris[1] = tris[1, 0]  # degenerate: a point, then a line; zeros; tiny and huge coordinates; negative zeros
    tris[2, 2] = tris[2, 1]
    tris[3] = 0
    tris[4] *= np.float32(1e-30)
    tris[5] *= np.float32(1e18)
    tris[6] = -0.0
    tri_normals = np.zeros((len(tris), 3, 4), np.float32)
    tri_normals[::3, 0, 3] = 1
    got = scene_compile.triangle_normals(tris, tri_normals)
    want = triangle_normals_numpy(tris, tri_normals)
    assert got.dtype == np.float32 and got.shape == (len(tris), 4)
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))
    assert np.allclose(np.linalg.norm(got[7:, :3], axis=1), 1, atol=1e-6) and np.array_equal(got[1], [0, 0, 1, 0])
    with pytest.raises(ValueError, match="rows"):
        scene_compile._triangle_normals.fill(tris, tri_normals[:-1], np.zeros((len(tris), 4), np.float32))


def test_the_bounds_are_made_on_first_use_from_the_device_copy():
    rng = np.random.default_rng(5)
    tris = rng.random((100, 3, 3), np.float32)
    geo = GeometryBuffers.build(tris, np.zeros((0, 4), np.float32))
    assert callable(geo.bounds_made)  # (not made by the build)
    rows = np.zeros((100, 3, 4), np.float32)  # the device's (n, 3, 4) rows, w unused
    rows[..., :3] = tris
    geo.bounds_from(rows[..., :3], np.zeros((0, 4), np.float32))
    del tris
    assert np.array_equal(geo.bounds, geometry_bounds(rows[..., :3].copy(), np.zeros((0, 4), np.float32)))
    assert not callable(geo.bounds_made)
