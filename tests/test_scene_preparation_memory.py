"""Scene preparation keeps one copy of each big array (worker/zero_copy.py, worker/render.py)
and gives the compiled scene the values of the straightforward computation.

* read-only device buffers are made over aligned host arrays (USE_HOST_PTR): the buffer
  holds that very array, read-only, and reads back its values; other arrays are copied
  to an aligned one once;
* compile_scene transforms each mesh vertex once and gathers the corners: bit for bit the
  per-corner transform (mirroring transform, shading normals, flipped normals included);
* compile_scene hands the BVH's input to ``on_geometry`` (the arrays it returns);
* a SceneRenderer's compiled triangles and (u, v)s are views of the device's arrays, with
  the values a fresh compile makes, and its per-triangle buffers are the compiled arrays.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from service.scene import validate_scene
from service.scene.transforms import compose, transform_normals, transform_points
from worker.render import SceneRenderer
from worker.scene_compile import compile_scene
from worker.zero_copy import ALIGN, aligned_empty, read_only_buffer


def _read(device, buf, like: np.ndarray) -> np.ndarray:
    out = np.empty_like(like)
    cl.enqueue_copy(device.queue, out, buf)
    return out


def test_a_buffer_over_an_aligned_array_is_that_array_and_reads_back(device):
    a = aligned_empty((1000, 4), np.float32)
    a[:] = np.random.default_rng(1).normal(size=a.shape)
    assert a.ctypes.data % ALIGN == 0
    buf = read_only_buffer(device.ctx, a)
    assert buf.host_array is a and not a.flags.writeable  # no copy; the device reads it from now on
    assert np.array_equal(_read(device, buf, a), a)
    with pytest.raises(ValueError):
        a[0, 0] = 1.0


def test_other_arrays_are_copied_once_to_an_aligned_one(device):
    raw = np.arange(4001, dtype=np.float32)
    odd = raw[1:]  # 4 bytes past an allocation: never ALIGN-aligned
    buf = read_only_buffer(device.ctx, odd)
    assert buf.host_array is not odd and buf.host_array.ctypes.data % ALIGN == 0 and odd.flags.writeable
    assert np.array_equal(_read(device, buf, odd), odd)
    ints = read_only_buffer(device.ctx, [[1, 2], [3, 4]], np.int32)
    assert ints.host_array.dtype == np.int32 and np.array_equal(ints.host_array, [[1, 2], [3, 4]])
    empty = read_only_buffer(device.ctx, np.zeros(0, np.float32))
    assert empty.size == 16 and not empty.host_array.any()  # OpenCL has no empty buffers


def _mesh_scene(transform: list, normals: bool, flip: bool) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(5)
    v = rng.normal(size=(40, 3))
    f = rng.integers(0, 40, size=(70, 3))
    n = rng.normal(size=(40, 3))
    mesh = {"type": "mesh", "vertices": v.tolist(), "indices": f.tolist(), "transform": transform, "flip_normals": flip}
    if normals:
        mesh["normals"] = n.tolist()
    d = {
        "camera": {"type": "perspective", "eye": [0, 0, 5], "target": [0, 0, 0], "fov": 40},
        "film": {"width": 16, "height": 16},
        "integrator": {"type": "path", "spp": 1},
        "shapes": [mesh, {"type": "sphere", "center": [0, 3, 0], "radius": 0.5, "emission": [4, 4, 4]}],
    }
    return d, v, f, n


@pytest.mark.parametrize("normals", [False, True])
@pytest.mark.parametrize("flip", [False, True])
def test_the_per_vertex_transform_is_the_per_corner_one_bit_for_bit(normals, flip):
    transform = [{"scale": [1.5, -0.7, 2.0]}, {"rotate_y": 33}, {"translate": [0.3, -1.0, 2.0]}]  # mirrors
    d, v, f, n = _mesh_scene(transform, normals, flip)
    cs = compile_scene(validate_scene(d))
    m = np.asarray(compose(validate_scene(d).shapes[0].transform), np.float64)
    order = [0, 2, 1] if (np.linalg.det(m[:3, :3]) < 0) != flip else [0, 1, 2]  # the winding M and flip leave
    want = transform_points(m, v[f].reshape(-1, 3)).reshape(-1, 3, 3)[:, order].astype(np.float32)
    assert cs.triangles.tobytes() == want.tobytes()
    if normals:
        wn = transform_normals(m, n[f].reshape(-1, 3)).reshape(-1, 3, 3)[:, order]
        wn = -wn if flip else wn
        assert cs.tri_normals[..., :3].tobytes() == wn.astype(np.float32).tobytes()
        assert (cs.tri_normals[..., 3] == 1.0).all()
    else:
        assert not cs.tri_normals.any()


def test_compile_scene_hands_the_bvh_input_to_on_geometry():
    d, *_ = _mesh_scene([{"translate": [0, 0, 1]}], False, False)
    seen = []
    cs = compile_scene(validate_scene(d), on_geometry=seen.append)
    assert len(seen) == 1
    g = seen[0]
    assert g.triangles is cs.triangles and g.spheres is cs.spheres and g.parallelograms is cs.parallelograms
    assert g.alpha_masks is cs.alpha_masks and len(g.spheres) == 1


def test_the_resident_scene_keeps_one_copy_of_the_per_triangle_arrays():
    d, *_ = _mesh_scene([{"rotate_x": 20}], True, False)
    d["shapes"].append({"type": "rectangle", "transform": [{"translate": [0, -2, 0]}]})
    sc = validate_scene(d)
    fresh = compile_scene(sc)
    r = SceneRenderer(sc)
    cs = r.compiled
    held = {id(b.host_array): b.host_array for b in r.scene_buffers.buffers}
    tri_verts = next(a for a in held.values() if a.shape == (len(fresh.triangles), 3, 4))
    assert np.shares_memory(cs.triangles, tri_verts)  # the compiled triangles are the device's
    assert cs.triangles.tobytes() == fresh.triangles.tobytes()
    assert cs.tri_uvs.tobytes() == fresh.tri_uvs.tobytes()
    assert any(np.shares_memory(cs.tri_uvs, a) for a in held.values())
    for name in ("tri_info", "tri_ng", "tri_normals"):  # buffers over the compiled arrays, not copies of them
        assert id(getattr(cs, name)) in held, name
        assert getattr(cs, name).tobytes() == getattr(fresh, name).tobytes(), name
