"""The per-triangle copies of a mesh scene's preparation, made faster, keep their bytes: the faces'
corners gathered by np.take (worker/scene_compile.py: face_corners) are fancy indexing's, and the
triangles' device array filled axis by axis (worker/scene_device.py) is the triangles with w = 0."""

from __future__ import annotations

import numpy as np
import pytest

from worker.scene_compile import face_corners


@pytest.mark.parametrize("aligned", [False, True])
@pytest.mark.parametrize("dtype, width", [(np.float32, 3), (np.float64, 3), (np.float64, 2), (np.float64, 4)])
def test_face_corners_are_fancy_indexings_bytes(dtype, width, aligned):
    """Also gathered into an aligned array (``aligned``: what a one-shape scene's arrays are made as)."""
    from worker.zero_copy import is_aligned

    rng = np.random.default_rng(7)
    rows = rng.normal(size=(500, width)).astype(dtype)
    rows[3] = -0.0  # signed zeros and NaN payloads travel as bits
    rows[4].view(np.uint32 if dtype == np.float32 else np.uint64)[:] = 0x7FC00001 if dtype == np.float32 else 0x7FF8000000000001
    faces = rng.integers(0, len(rows), (2000, 3))
    for f in (faces, faces[:, [0, 2, 1]], faces.astype(np.int32), faces[::3]):  # flipped winding: a strided view
        got, want = face_corners(rows, f, aligned=aligned), rows[f]
        assert got.shape == want.shape == (len(f), 3, width) and got.dtype == want.dtype
        assert got.tobytes() == want.tobytes()
        assert is_aligned(got) or not aligned
    negative = faces - len(rows)  # fancy indexing counts a negative index from the end: so does face_corners
    assert face_corners(rows, negative, aligned=aligned).tobytes() == rows[faces].tobytes()


@pytest.mark.parametrize("aligned", [False, True])
def test_face_corners_refuse_an_index_out_of_range_as_indexing_does(aligned):
    rows = np.zeros((4, 3))
    for bad in ([[0, 1, 4]], [[0, -5, 1]]):
        with pytest.raises(IndexError):
            rows[np.array(bad)]
        with pytest.raises(IndexError):
            face_corners(rows, np.array(bad), aligned=aligned)


def test_the_device_triangles_are_the_compiled_ones_with_w_zero(device):
    import pyopencl as cl

    from service.scene import validate_scene
    from tests.scenes import scene
    from worker.scene_compile import compile_scene
    from worker.scene_device import SceneBuffers

    rng = np.random.default_rng(3)
    vertices = rng.uniform(-1, 1, (60, 3)).round(6).tolist()
    indices = rng.integers(0, 60, (90, 3)).tolist()
    mesh = {"type": "mesh", "vertices": vertices, "indices": indices, "transform": [{"rotate_y": 31}, {"rotate_x": 17}]}
    cs = compile_scene(validate_scene(scene([mesh], lights=[{"type": "point", "position": [0, 3, 0], "intensity": 1.0}])))
    want = cs.triangles.copy()
    sb = SceneBuffers(device, cs)
    tri_verts = sb.buffers[0]  # (made last, listed first)
    got = np.empty((len(want), 3, 4), np.float32)
    assert tri_verts.size == got.nbytes
    cl.enqueue_copy(device.queue, got, tri_verts)
    device.queue.finish()
    assert got[..., :3].tobytes() == want.tobytes()
    assert not got[..., 3].view(np.uint32).any()
    assert sb.triangles_view.tobytes() == want.tobytes()
