"""Moving meshes under motion blur (worker/motion_blur.py: moving_triangles; worker/bvh/moving_triangles.py;
kernels/geometry/moving_triangle_intersector.cl).

* The BVH over the shutter: every moving triangle is in exactly one leaf, whose box holds the triangle at
  both ends of the shutter (so at every time between: brute force over the tree); the static triangles keep
  their ids and vertex rows.
* Rays at random times over the shutter hit what brute force over the triangles interpolated at those
  times hits, closest and any hit.
* A box moving and turning across the frame with the shutter open converges to the average of stills at
  evenly spaced times (block error falls with spp); tiled == untiled; a mesh held still over the shutter
  (its track's keys equal) renders the same bits as with the shutter closed.
"""

from __future__ import annotations

import numpy as np
import pytest
from geometry_kernels import closest_of, device, ref_triangles

import kernels
from service.scene import SceneError, validate_scene
from service.scene.timeline import scene_at
from tests.bvh_walk import walk_tree
from tests.image_blocks import blocks
from tests.test_motion_blur import CLOSE, FRAME, OPEN, moving, stills_average
from worker.bvh.build import EMPTY_REF, SPH_ROWS, TRI_ROWS, build_bvh, decode_leaf
from worker.bvh.moving_triangles import MovingTriangles
from worker.geometry import GeometryBuffers
from worker.render import render_frame

EDGE = 1e-4


def moving_scene(rng, n_static=400, n_moving=300):
    """Static and moving random triangles (the moving ones translate by up to 1.5 and turn a little)."""
    c = rng.uniform(-4, 4, (n_static + n_moving, 1, 3))
    tris = (c + rng.normal(scale=0.3, size=(n_static + n_moving, 3, 3))).astype(np.float32)
    index = np.sort(rng.choice(len(tris), n_moving, replace=False))
    v0 = tris[index].astype(np.float64)
    angle = rng.uniform(-0.3, 0.3, n_moving)
    rot = np.zeros((n_moving, 3, 3))
    rot[:, 0, 0] = rot[:, 1, 1] = np.cos(angle)
    rot[:, 0, 1], rot[:, 1, 0] = -np.sin(angle), np.sin(angle)
    rot[:, 2, 2] = 1
    centre = v0.mean(axis=1, keepdims=True)
    v1 = np.einsum("kij,kvj->kvi", rot, v0 - centre) + centre + rng.uniform(-1.5, 1.5, (n_moving, 1, 3))
    return tris, MovingTriangles.two_steps(index.astype(np.int64), v0, v1)


def test_bounds_hold_every_moving_triangle_at_both_ends():
    tris, mt = moving_scene(np.random.default_rng(3))
    sph = np.array([[0.0, 0.0, 0.0, 0.5], [2.0, 1.0, 0.0, 0.3]], np.float32)
    bvh = build_bvh(tris, sph, moving_triangles=mt)
    assert bvh.stats["n_moving_triangles"] == len(mt)
    W = bvh.packet_width
    slot = {int(i): j for j, i in enumerate(mt.index)}
    found_moving, found_static, found_spheres = [], [], []

    def leaf(ref, lo, hi):
        kind, npk, off = decode_leaf(ref)
        rows = TRI_ROWS if kind == 0 else SPH_ROWS
        assert kind in (0, 1)
        for p in range(npk):
            base = (off + p * rows) * W
            pk = bvh.prims[base : base + rows * W].reshape(rows, W)
            if kind == 0:  # static triangles: the scene's ids, and their own vertex rows
                ids = pk[rows - 1].view(np.int32)
                assert not np.isin(ids, mt.index).any()
                np.testing.assert_array_equal(pk[0:3].T, tris[ids][:, 0])
                np.testing.assert_array_equal(pk[3:6].T, tris[ids][:, 1] - tris[ids][:, 0])
                found_static.extend(np.unique(ids).tolist())
                continue
            for lane in range(W):
                if not pk[3, lane] < 0:  # a sphere
                    found_spheres.append(int(pk[5, lane : lane + 1].view(np.int32)[0]))
                    continue
                rec = bvh.prims[base + int(pk[4, lane : lane + 1].view(np.int32)[0]) :][:24]
                if rec[15] != 2:  # (an ellipsoid or moving sphere)
                    continue
                tid = int(rec[19:20].view(np.int32)[0])
                j = slot[tid]
                found_moving.append(tid)
                for ends in (mt.v0[j], mt.v1[j]):
                    assert np.all(ends >= lo) and np.all(ends <= hi), (tid, ends, lo, hi)
                # the record interpolates the vertices: at u = 0 and 1 its v0 + u dv0 ... are the two ends
                for u, ends in ((0.0, mt.v0[j]), (1.0, mt.v1[j])):
                    v0 = rec[0:3] + np.float32(u) * rec[9:12]
                    e1 = rec[3:6] + np.float32(u) * rec[12:15]
                    e2 = rec[6:9] + np.float32(u) * rec[16:19]
                    np.testing.assert_allclose(np.stack([v0, v0 + e1, v0 + e2]), ends, atol=1e-5)
                    # and so are the points in between: inside the box too (convexity, checked)
                mid = 0.5 * (mt.v0[j] + mt.v1[j])
                assert np.all(mid >= lo) and np.all(mid <= hi)

    walk_tree(bvh, leaf)
    assert sorted(set(found_moving)) == sorted(mt.index.tolist())
    static = np.setdiff1d(np.arange(len(tris)), mt.index)
    assert sorted(set(found_static)) == static.tolist()
    assert sorted(set(found_spheres)) == [0, 1]


TRACE_AT = r"""
#include "geometry/scene_intersect.cl"
// closest and any hit of rays at their own times (dir.w, [0, 1) over the shutter)
__kernel void trace_at(GEOMETRY_PARAMS, __global const float4* restrict org, __global const float4* restrict dir, int n,
                       __global float4* restrict out, __global int* restrict occ) {
    const int i = get_global_id(0);
    if (i >= n) return;
    const SceneGeometry g = scene_geometry(GEOMETRY_PARAMS_ARGS);
    Hit h;
    const bool hit = bvh_closest_at(g.nodes, g.prims, g.root, org[i].xyz, dir[i].xyz, org[i].w, dir[i].w, &h);
    out[i] = hit ? (float4)(h.t, h.u, h.v, as_float(h.prim)) : (float4)(-1.0f, 0.0f, 0.0f, as_float(BVH_EMPTY_REF));
    occ[i] = bvh_occluded_at(g.nodes, g.prims, g.root, org[i].xyz, dir[i].xyz, org[i].w, dir[i].w) ? 1 : 0;
}
"""


def test_rays_at_their_times_hit_what_brute_force_hits():
    import pyopencl as cl

    rng = np.random.default_rng(4)
    tris, mt = moving_scene(rng)
    dev = device()
    geo = GeometryBuffers.build(tris, np.zeros((0, 4), np.float32), moving_triangles=mt).upload(dev)
    n_times, per = 16, 96
    times = (np.arange(n_times) + 0.5) / n_times
    o = rng.uniform(-6, 6, (n_times * per, 3)).astype(np.float32)
    d = (rng.normal(size=(n_times * per, 3)) * rng.uniform(0.2, 5.0, (n_times * per, 1))).astype(np.float32)
    org = np.concatenate([o, np.full((len(o), 1), 3.0e38, np.float32)], 1)
    dirs = np.concatenate([d, np.repeat(times, per)[:, None].astype(np.float32)], 1)
    mf = cl.mem_flags
    ob = cl.Buffer(dev.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=org)
    db = cl.Buffer(dev.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=dirs)
    out, occ = np.empty((len(o), 4), np.float32), np.empty(len(o), np.int32)
    outb, occb = cl.Buffer(dev.ctx, mf.WRITE_ONLY, out.nbytes), cl.Buffer(dev.ctx, mf.WRITE_ONLY, occ.nbytes)
    prog = dev.program(kernels.source_from_text(TRACE_AT), tuple(geo.kernel_args.build_options))
    size = (dev.global_size(len(o)),), (dev.local_size,)
    cl.Kernel(prog, "trace_at")(dev.queue, *size, *geo.kernel_args, ob, db, np.int32(len(o)), outb, occb)
    cl.enqueue_copy(dev.queue, out, outb)
    cl.enqueue_copy(dev.queue, occ, occb)
    t, u, v, prim = out[:, 0], out[:, 1], out[:, 2], out[:, 3].copy().view(np.int32)
    checked = moving_hits = 0
    for k, time in enumerate(times):
        at = tris.astype(np.float64).copy()
        at[mt.index] = mt.v0 + time * (mt.v1 - mt.v0)
        rows = slice(k * per, (k + 1) * per)
        ts, _, _, _, margin, _ = ref_triangles(o[rows], d[rows], at.astype(np.float32))
        idx, best, second = closest_of(ts)
        near = (ts <= best[:, None] * (1 + 1e-3) + 1e-6) | ~np.isfinite(ts)
        clear = ~((np.abs(margin) <= EDGE) & near).any(axis=1)
        hit_ref = np.isfinite(best)
        assert np.array_equal((prim[rows] != EMPTY_REF)[clear], hit_ref[clear])
        assert np.array_equal(occ[rows].astype(bool)[clear], hit_ref[clear])
        both = clear & hit_ref & (second > best * (1 + 1e-4))
        assert np.array_equal(prim[rows][both], idx[both])
        np.testing.assert_allclose(t[rows][both], best[both], rtol=2e-5)
        # the barycentrics are of the triangle at the ray's time
        T = at[idx[both]]
        p_bary = T[:, 0] + u[rows][both, None] * (T[:, 1] - T[:, 0]) + v[rows][both, None] * (T[:, 2] - T[:, 0])
        p_ray = o[rows][both] + t[rows][both, None] * d[rows][both]
        assert np.max(np.abs(p_bary - p_ray), initial=0.0) < 1e-4
        checked += int(clear.sum())
        moving_hits += int(np.isin(idx[both], mt.index).sum())
    assert checked > 0.9 * len(o) and moving_hits > 50, (checked, moving_hits)


def box_moving(spp: int, tile: int = 32, shutter=(OPEN, CLOSE), seed: int = 5) -> dict:
    """The sphere of test_motion_blur's scene replaced by a box that slides across the frame and turns."""
    d = moving(spp, tile, shutter, seed)
    d["shapes"][0] = {"type": "box", "material": {"type": "diffuse", "reflectance": [0.8, 0.4, 0.2]}}
    turn = [0, 0.3826834, 0, 0.9238795]  # 45 degrees about y
    d["animation"]["tracks"] = [
        {
            "target": "shapes[0].transform",
            "keys": [
                {"frame": 1, "value": {"translate": [-1.6, 0, 0], "scale": 0.7}},
                {"frame": 3, "value": {"translate": [1.6, 0, 0], "rotate": turn, "scale": 0.7}},
            ],
        }
    ]
    return d


def render(d: dict) -> np.ndarray:
    image, _ = render_frame(scene_at(validate_scene(d), FRAME))
    return image.rgba.astype(np.float64)


def test_a_moving_box_converges_to_the_average_of_stills():
    ref = stills_average(n=16, spp=32, scene_of=box_moving)
    errors = []
    for spp in (16, 256):
        blur = render(box_moving(spp))
        errors.append(np.abs(blocks(blur[..., :3], 8) - blocks(ref[..., :3], 8)).mean())
    sharp = render(box_moving(256, shutter=(0.0, 0.0)))
    sharp_error = np.abs(blocks(sharp[..., :3], 8) - blocks(ref[..., :3], 8)).mean()
    assert errors[1] < 0.6 * errors[0], errors
    assert errors[1] < 0.25 * sharp_error, (errors, sharp_error)
    assert np.abs(blur[..., 3] - ref[..., 3]).max() < 0.2  # the streak's coverage


def test_a_moving_box_is_the_same_tiled_and_untiled():
    assert np.array_equal(render(box_moving(8, tile=32)), render(box_moving(8, tile=8)))


def test_a_mesh_held_still_over_the_shutter_keeps_its_bits():
    """A mesh whose transform track holds (equal keys) and a static box: nothing moves, the bits are the
    shutter-closed frame's."""
    d = box_moving(8)
    key = {"translate": [0.3, 0.1, 0.2], "scale": 0.6}
    d["animation"]["tracks"][0]["keys"] = [{"frame": 1, "value": key}, {"frame": 3, "value": key}]
    tri = {"type": "mesh", "vertices": [[-1, -1, 0], [1, -1, 0], [0, 1, 0.5]], "indices": [[0, 1, 2]]}
    d["shapes"].append({**tri, "transform": [{"translate": [0.6, 0.2, 0.5]}]})
    closed = {**d, "camera": {**d["camera"], "shutter": {"open": 0.0, "close": 0.0}}}
    assert np.array_equal(render(d), render(closed))


@pytest.mark.parametrize("shape", [{"type": "rectangle"}, {"type": "quad", "vertices": [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]}])
def test_moving_rectangles_and_quads_are_accepted_emitting_ones_too(shape):
    d = box_moving(4)
    d["shapes"][0] = {**shape, "material": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5]}}
    validate_scene(d)
    d["shapes"][0]["emission"] = [1, 1, 1]  # (sampled where it is at the sample's time: tests/test_motion_emitters.py)
    validate_scene(d)
    d["integrator"] = {"type": "bdpt"}  # (its subpaths at the sample's time: tests/test_motion_bdpt.py)
    d["lights"] = [{"type": "point", "position": [1, 2, 3], "intensity": 6}]
    validate_scene(d)
    d["integrator"] = {"type": "photon"}  # (a time per pass: tests/test_motion_photon.py)
    validate_scene(d)


def test_packet_and_per_lane_traversals_render_a_moving_box_alike():
    """The path tracer's two ways of tracing (integrators/packet_trace.cl's packet traversal and the core's
    per-ray one) meet the moving triangles' record lanes alike."""
    from tests.test_path_packets import assert_same_image, render_with

    sc = scene_at(validate_scene(box_moving(8)), FRAME)
    packets, per_lane = render_with(sc, packet_mode=True), render_with(sc, packet_mode=False)
    assert_same_image(packets, per_lane)
    assert not np.array_equal(packets, render_with(scene_at(validate_scene(box_moving(8, shutter=(0.0, 0.0))), FRAME), packet_mode=True))
