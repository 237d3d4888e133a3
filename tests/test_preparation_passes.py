"""The preparation's faster passes give what the plain ones give: two-thread row halves, the
mapped prepared-BVH file, the key's two-half hash, the joined constant rows."""

from __future__ import annotations

import hashlib
import json
import threading

import numpy as np
import pytest

from worker.bvh import prepared
from worker.row_halves import MIN_ROWS, in_halves
from worker.scene_compile import Rows, _joined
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
