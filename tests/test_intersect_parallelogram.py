"""Ray–parallelogram intersector (kernels/geometry/parallelogram_intersector.cl): the two
triangles of a rectangle, quad or box face tested as one primitive.

* Single parallelograms on PoCL against a float64 reference and against brute-force
  triangle hits: the same hits, and the reported triangle and barycentrics are the
  ones the triangle pair gives (u >= v: a with (u - v, v), else b with (u, v - u)).
* The rounding error of the four edge functions stays well inside the tolerance.
* Watertightness: rays aimed at the shared edges and corners of closed meshes of
  parallelograms (boxes, tiled boxes under affine maps whose float32 corners do
  not close exactly) and of parallelograms mixed with triangles never leak; the
  closure slack and the tolerance both have teeth.
* The BVH with parallelograms (builder structure, closest / any hit, the packet
  traversal of the path tracer) answers as the triangle-only BVH does, and whole
  renders stay the same image.
* Scene compilation pairs exactly the rectangles, parallelogram quads and box faces.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from geometry_kernels import random_unit, ray_records, ref_triangles, run_pairs

import kernels
from service.scene import validate_scene
from tests.bvh_walk import walk_tree
from tests.scenes import scene
from worker.bvh.build import (
    EMPTY_REF,
    LEAF_PAR,
    LEAF_SPH,
    LEAF_TRI,
    NODE_FLOATS,
    PAR_ROWS,
    SPH_ROWS,
    TRI_ROWS,
    build_bvh,
    closure_slack,
    decode_leaf,
    parallelogram_packets,
)
from worker.geometry import PAR_CLOSURE_TOL, GeometryBuffers, RayQueries, find_parallelograms, parallelogram_mask
from worker.scene_compile import _BOX_QUADS, _QUAD_TRIS, compile_scene

ROOT = Path(__file__).resolve().parents[1]
TRI_TOL = 1.5e-7  # kernels/geometry/triangle_intersector_moeller.cl
NO_HIT = np.iinfo(np.int32).min


@pytest.fixture(scope="module")
def dev():
    from worker.device import default_device

    return default_device()


def run_par_pairs(device, corners, o, d, tmax=3.0e38, options=()):
    """Device results for every (ray, parallelogram) pair (see `run_pairs`)."""
    return run_pairs(device, "par", corners, o, d, tmax, options)


def ref_parallelograms(o, d, corners):
    """float64 ray–parallelogram on the device's own inputs (p0, e1 = fl(p1 - p0),
    e2 = fl(p3 - p0)): t (inf: miss), u, v, hit, margin (distance to the nearest edge in
    (u, v) units), |cos| of the incidence, each (n_rays, n_par)."""
    c = np.asarray(corners, np.float32)
    p0 = c[:, 0].astype(np.float64)
    e1 = (c[:, 1] - c[:, 0]).astype(np.float64)
    e2 = (c[:, 3] - c[:, 0]).astype(np.float64)
    O = np.asarray(o, np.float64)[:, None]
    D = np.asarray(d, np.float64)[:, None]
    P = np.cross(D, e2[None])
    det = np.sum(e1[None] * P, -1)
    S = O - p0[None]
    Q = np.cross(S, e1[None])
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.sum(S * P, -1) / det
        v = np.sum(D * Q, -1) / det
        t = np.sum(e2[None] * Q, -1) / det
        n = np.cross(e1, e2)[None]
        cos = np.abs(np.sum(n * D, -1)) / (np.linalg.norm(n, axis=-1) * np.linalg.norm(D, axis=-1))
    margin = np.minimum.reduce([u, v, 1 - u, 1 - v])
    ok = np.isfinite(t) & (det != 0)
    hit = ok & (margin >= 0) & (t > 0)
    return np.where(hit, t, np.inf), u, v, hit, np.where(ok, margin, -np.inf), np.nan_to_num(cos)


def random_parallelograms(rng, n, spread=2.0, size=0.7):
    """float32 corners (n, 4, 3) of float64 parallelograms (p2 = p1 + p3 - p0 before rounding)."""
    p0 = rng.uniform(-spread, spread, (n, 3))
    e1 = rng.normal(scale=size, size=(n, 3))
    e2 = rng.normal(scale=size, size=(n, 3))
    return np.stack([p0, p0 + e1, p0 + e1 + e2, p0 + e2], 1).astype(np.float32)


def pair_triangles(corners):
    """The triangles a = (p0, p1, p2), b = (p0, p2, p3) of each parallelogram: (2n, 3, 3), a at 2j."""
    c = np.asarray(corners, np.float32)
    return c[:, _QUAD_TRIS].reshape(-1, 3, 3)


# ---- single parallelograms ------------------------------------------------------------


def test_random_rays_match_float64_and_the_triangle_pair(dev):
    rng = np.random.default_rng(11)
    corners = random_parallelograms(rng, 200)
    assert (closure_slack(corners) > 0).mean() > 0.5  # most float32 corners do not close exactly
    n = 1500
    o = rng.uniform(-4, 4, (n, 3)).astype(np.float32)
    tgt = corners[rng.integers(0, len(corners), n)].mean(axis=1) + rng.normal(scale=0.3, size=(n, 3))
    d = np.where(rng.random((n, 1)) < 0.6, tgt - o, rng.normal(size=(n, 3))).astype(np.float32)
    d *= rng.uniform(0.2, 5.0, (n, 1)).astype(np.float32)  # unnormalised directions
    res = run_par_pairs(dev, corners, o, d)
    t_ref, u_ref, v_ref, hit_ref, margin, cos = ref_parallelograms(o, d, corners)
    hit = res["t"] > 0
    clear = np.abs(margin) > 1e-4
    assert hit_ref.sum() > 2000
    assert np.array_equal(hit[clear], hit_ref[clear])
    assert np.array_equal(res["any"], hit)
    both = hit & hit_ref
    np.testing.assert_allclose(res["t"][both], t_ref[both], rtol=2e-5, atol=1e-6)
    # the triangle it lies in, with that triangle's barycentrics
    j = np.broadcast_to(np.arange(len(corners)), hit.shape)
    in_b = v_ref > u_ref
    good = both & (cos > 0.05) & (np.abs(u_ref - v_ref) > 1e-4)
    np.testing.assert_array_equal(res["prim"][good], (2 * j + in_b)[good])
    np.testing.assert_allclose(res["u"][good], np.where(in_b, u_ref, u_ref - v_ref)[good], atol=2e-5)
    np.testing.assert_allclose(res["v"][good], np.where(in_b, v_ref - u_ref, v_ref)[good], atol=2e-5)

    # ... which is what brute force over the float32 triangle pair reports
    tris = pair_triangles(corners)
    tt, tu, tv, thit, tmargin, _ = ref_triangles(o, d, tris)
    tt, tu, tv = (x.reshape(n, -1, 2) for x in (tt, tu, tv))
    thit, tmargin = thit.reshape(n, -1, 2), tmargin.reshape(n, -1, 2)
    tri_clear = np.all(np.abs(tmargin) > 1e-4, axis=2)  # neither triangle near one of its edges
    sel = tri_clear & clear & (cos > 0.05)
    assert np.array_equal(hit[sel], thit.any(axis=2)[sel])
    sel &= hit
    which = np.argmax(thit, axis=2)
    np.testing.assert_array_equal(res["prim"][sel], (2 * j + which)[sel])
    take = lambda x: np.take_along_axis(x, which[..., None], 2)[..., 0]  # noqa: E731
    np.testing.assert_allclose(res["t"][sel], take(tt)[sel], rtol=2e-5)
    np.testing.assert_allclose(res["u"][sel], take(tu)[sel], atol=2e-5)
    np.testing.assert_allclose(res["v"][sel], take(tv)[sel], atol=2e-5)


LEAF_PAIRS_KERNEL = r"""
#include "geometry/scene_intersect.cl"
// every (ray, parallelogram) pair through par_single_closest, the per-ray walk's test of a
// packet of one parallelogram (padded with copies), and through par_packet_closest, the
// packet test: t (-1 miss), u, v, prim of each
__kernel void leaf_pairs(__global const float* restrict packets, int n_prim, __global const float4* restrict org,
                         __global const float4* restrict dir, int n_rays, __global float4* restrict leaf_out,
                         __global float4* restrict packet_out) {
    const int gid = get_global_id(0);
    if (gid >= n_prim * n_rays) return;
    const int r = gid / n_prim, j = gid - r * n_prim;
    const float3 o = org[r].xyz, d = dir[r].xyz;
    const float dsc = fabs(d.x) + fabs(d.y) + fabs(d.z);
    __global const float* pk = packets + (size_t)j * PAR_ROWS * GEOM_PACKET_W;
    ParLeafHit h;
    h.t = org[r].w;
    h.found = 0;
    par_single_closest(pk, o, d, dsc, &h);
    leaf_out[gid] = h.found ? (float4)(h.t, h.u, h.v, as_float(h.prim)) : (float4)(-1.0f, 0.0f, 0.0f, as_float(-1));
    float t = org[r].w, u = 0.0f, v = 0.0f;
    int prim = -1;
    const bool hit = par_packet_closest(pk, o, d, dsc, &t, &u, &v, &prim);
    packet_out[gid] = hit ? (float4)(t, u, v, as_float(prim)) : (float4)(-1.0f, 0.0f, 0.0f, as_float(-1));
}
"""


def test_one_parallelogram_leaf_is_the_packet_test_bit_for_bit(dev):
    """A room's wall is a leaf of one packet holding one parallelogram in every lane; the walk
    tests it with scalar arithmetic (par_single_closest) instead of the 8-lane packet test. The
    same hits, t, u, v and triangle, bit for bit, tmax bounding both."""
    import pyopencl as cl

    rng = np.random.default_rng(23)
    corners = random_parallelograms(rng, 64)
    n = 800
    o = rng.uniform(-4, 4, (n, 3)).astype(np.float32)
    tgt = corners[rng.integers(0, len(corners), n)].mean(axis=1) + rng.normal(scale=0.3, size=(n, 3))
    d = (np.where(rng.random((n, 1)) < 0.7, tgt - o, rng.normal(size=(n, 3))) * rng.uniform(0.2, 5.0, (n, 1))).astype(np.float32)
    tmax = np.where(rng.random(n) < 0.5, 3.0e38, rng.uniform(0.5, 8.0, n)).astype(np.float32)
    org, dirs = ray_records(o, d, tmax)
    prog = dev.program(kernels.source_from_text(LEAF_PAIRS_KERNEL))
    mf = cl.mem_flags
    bufs = [cl.Buffer(dev.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a) for a in (parallelogram_packets(corners), org, dirs)]
    m = n * len(corners)
    outs = [np.empty((m, 4), np.float32) for _ in range(2)]
    obufs = [cl.Buffer(dev.ctx, mf.WRITE_ONLY, x.nbytes) for x in outs]
    k = cl.Kernel(prog, "leaf_pairs")
    k(dev.queue, (dev.global_size(m),), (dev.local_size,), bufs[0], np.int32(len(corners)), bufs[1], bufs[2], np.int32(n), *obufs)
    for x, b in zip(outs, obufs, strict=True):
        cl.enqueue_copy(dev.queue, x, b)
    leaf, packet = outs
    hit = packet[:, 0] > 0
    assert hit.sum() > 500 and (~hit).sum() > 1000
    assert (hit & (tmax.repeat(len(corners)) < 3.0e38)).sum() > 150  # hits under a finite tmax as well
    np.testing.assert_array_equal(leaf.view(np.int32), packet.view(np.int32))
    assert np.all(leaf[hit, 0] < tmax.repeat(len(corners))[hit])


def test_tmax_bounds_the_hit(dev):
    rng = np.random.default_rng(12)
    corners = random_parallelograms(rng, 80, spread=1.0)
    n = 800
    o = rng.uniform(-3, 3, (n, 3)).astype(np.float32)
    d = (corners[rng.integers(0, len(corners), n)].mean(axis=1) - o).astype(np.float32)
    t_ref = ref_parallelograms(o, d, corners)[0]
    tmax = np.float32(0.7)
    res = run_par_pairs(dev, corners, o, d, tmax=tmax)
    far = np.isfinite(t_ref) & (np.abs(t_ref - tmax) > 1e-4)
    assert np.array_equal((res["t"] > 0)[far], (t_ref < tmax)[far])
    assert np.array_equal(res["any"][far], (t_ref < tmax)[far])
    assert np.all(res["t"][res["t"] > 0] < tmax)


def test_degenerate_parallelograms_and_rays_in_the_plane_never_hit(dev):
    rng = np.random.default_rng(13)
    p = rng.uniform(-1, 1, (150, 3))
    q = rng.uniform(-1, 1, (150, 3))
    s = rng.uniform(-2, 2, (150, 1))
    degenerate = np.concatenate(
        [
            np.stack([p, p, p, p], 1),  # a point
            np.stack([p, q, q, p], 1),  # e2 = 0
            np.stack([p, p, q, q], 1),  # e1 = 0
            np.stack([p, q, q + s * (q - p), p + s * (q - p)], 1),  # e2 parallel to e1
        ]
    ).astype(np.float32)
    n = 400
    k = rng.integers(0, len(degenerate), n)
    w = rng.random((n, 1))
    aim = degenerate[k, 0] * w + degenerate[k, 1] * (1 - w)
    o = rng.uniform(-3, 3, (n, 3)).astype(np.float32)
    res = run_par_pairs(dev, degenerate, o, (aim - o).astype(np.float32))
    assert not (res["t"] > 0).any() and not res["any"].any()
    assert all(np.isfinite(res[x]).all() for x in ("t", "u", "v"))
    # rays in the plane z = 0 of an axis-aligned square: no hit, nothing NaN
    sq = np.array([[[0, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0]]], np.float32)
    o2 = np.concatenate([rng.uniform(-1, 3, (500, 2)), np.zeros((500, 1))], 1).astype(np.float32)
    d2 = np.concatenate([rng.normal(size=(500, 2)), np.zeros((500, 1))], 1).astype(np.float32)
    res2 = run_par_pairs(dev, sq, o2, d2)
    assert not res2["any"].any() and np.all(res2["t"] == -1)
    assert np.all(np.isfinite(res2["raw"]))


def test_tolerance_bounds_the_rounding_error_with_margin(dev):
    """The four edge functions uu, vv, det - uu, det - vv are computed within half the
    TRI_TOL part of the tolerance of their float64 values (origins up to 1e4 sizes away,
    unnormalised directions), as the triangles' are."""
    rng = np.random.default_rng(14)
    worst = 0.0
    for dist in (1.0, 30.0, 1e3, 1e4):
        corners = random_parallelograms(rng, 64, spread=5.0, size=1.0)
        n = 1000
        tgt = rng.uniform(-5, 5, (n, 3))
        dirn = random_unit(rng, n)
        o = (tgt - dirn * dist).astype(np.float32)
        d = (dirn * rng.uniform(0.1, 10, (n, 1))).astype(np.float32)
        raw = run_par_pairs(dev, corners, o, d)["raw"]
        c = corners.astype(np.float64)
        e1 = (corners[:, 1] - corners[:, 0]).astype(np.float64)[None]
        e2 = (corners[:, 3] - corners[:, 0]).astype(np.float64)[None]
        O, Dd = o.astype(np.float64)[:, None], d.astype(np.float64)[:, None]
        P = np.cross(Dd, e2)
        det = np.sum(e1 * P, -1)
        S = O - c[None, :, 0]
        uu = np.sum(S * P, -1)
        vv = np.sum(Dd * np.cross(S, e1), -1)
        sgn = np.where(det < 0, -1.0, 1.0)
        uu, vv, det = uu * sgn, vv * sgn, det * sgn
        ok = (raw[..., 2] > 0) & (det > 0)
        esc = np.abs(e1).sum(-1) + np.abs(e2).sum(-1)
        dk = closure_slack(corners).astype(np.float64)[None]
        tol = raw[..., 3].astype(np.float64) * (TRI_TOL * esc) / (TRI_TOL * esc + dk)  # the rounding part
        dev_uu, dev_vv, dev_det = (raw[..., i].astype(np.float64) for i in range(3))
        err = np.maximum.reduce(
            [np.abs(dev_uu - uu), np.abs(dev_vv - vv), np.abs((dev_det - dev_uu) - (det - uu)), np.abs((dev_det - dev_vv) - (det - vv))]
        )
        worst = max(worst, float(np.max((err / tol)[ok])))
    print(f"largest rounding error: {worst:.3f} of the tolerance")
    assert 0.01 < worst < 0.5, f"rounding error reached {worst:.3f} of the tolerance"


# ---- watertightness -------------------------------------------------------------------


def affine(rng, offset=0.0, shear=0.3):
    """A random rotation with some shear and scale, and a translation."""
    from scipy.spatial.transform import Rotation

    m = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix() @ (np.eye(3) + rng.uniform(-shear, shear, (3, 3)))
    return m, rng.uniform(-1, 1, 3) + offset


def tiled_box(rng, k, offset=0.0, jitter=0.0):
    """A closed box whose faces are k x k grids of cells, corners from one float64 lattice
    under an affine map, rounded to float32 once: cells are parallelograms up to rounding,
    neighbouring cells share their corners bit for bit. (12 k^2 triangles, pairs at 2i.)
    jitter: lattice points move by up to jitter x the cell size per axis (the same move
    wherever a point occurs), so that the cells are parallelograms only to about that."""
    m, b = affine(rng, offset)
    g = np.linspace(0.0, 1.0, k + 1)
    tris = []
    for q in _BOX_QUADS:
        o, u, v = q[0], q[1] - q[0], q[3] - q[0]
        for i in range(k):
            for j in range(k):
                c = np.array(
                    [o + g[i] * u + g[j] * v, o + g[i + 1] * u + g[j] * v, o + g[i + 1] * u + g[j + 1] * v, o + g[i] * u + g[j + 1] * v]
                )
                tris.append(c[_QUAD_TRIS])
    p = np.concatenate(tris).reshape(-1, 3)
    if jitter:
        h = np.sin(p @ np.array([[12.9898, 4.1414, 93.989], [78.233, 39.346, 11.135], [37.719, 73.156, 52.235]]))
        p = p + (np.modf(h * 43758.5453)[0] * 2.0 - 1.0) * jitter / k  # deterministic per point
    return (p @ m.T + b).reshape(-1, 3, 3).astype(np.float32)


JITTER = PAR_CLOSURE_TOL / 3  # closure errors up to ~1.6x the limit: ~80 % of the cells pass it


def quad_edge_rays(rng, corners, n, dist_scale, inside, depth=1.0):
    """Rays aimed exactly at corners and at points of edges of the given quads, from
    dist_scale radii outside or from inside (depth: the fraction of the way from the
    aimed point to a random inner point: small values start near the surface)."""
    k = rng.integers(0, len(corners), n)
    e = rng.integers(0, 4, n)
    a = corners[k, e].astype(np.float64)
    b = corners[k, (e + 1) % 4].astype(np.float64)
    s = np.where(rng.random(n) < 0.3, 0.0, rng.random(n))  # 30 % corners, others edges
    aim = (a + s[:, None] * (b - a)).astype(np.float32)
    center = corners.reshape(-1, 3).astype(np.float64).mean(axis=0)
    radius = np.abs(corners.reshape(-1, 3) - center).max()
    if inside:  # (convex meshes) half way from the centre to a random point of the hull
        v = corners.reshape(-1, 3).astype(np.float64)
        w = rng.dirichlet(np.ones(6), n)
        hull = np.einsum("nk,nkj->nj", w, v[rng.integers(0, len(v), (n, 6))])
        o = aim + (0.5 * (center + hull) - aim) * depth
    else:
        o = center + random_unit(rng, n) * radius * dist_scale * rng.uniform(1.0, 3.0, (n, 1))
    o = o.astype(np.float32)
    return o, (aim - o).astype(np.float32)


def assert_watertight(q, o, d, radius, inside, what):
    """Every ray hits, and not beyond the aimed point o + d: from outside t <= 1 + 2e-4 (a
    ray through the surface would hit the far side, at 1 + 2 / 3000 at least), from
    inside (where the aimed point is the first hit) within 1e-3 radii of o + d (t itself
    may exceed 1 at grazing incidence, where the float32 rounding of the aim moves the
    hit along the face); the any-hit query agrees."""
    t, _, _, prim = q.closest(o, d)
    assert np.all(t > 0), f"{np.sum(t <= 0)} rays leaked ({what})"
    if inside:
        miss = np.abs((o + t[:, None].astype(np.float64) * d) - (o.astype(np.float64) + d)).max(axis=1)
        assert np.all(miss < 1e-3 * radius), f"{np.sum(miss >= 1e-3 * radius)} rays went through ({what})"
    else:
        assert np.all(t <= 1.0 + 2e-4), f"{np.sum(t > 1.0 + 2e-4)} rays went through ({what})"
    assert q.occluded(o, d, (np.maximum(t, 1.0) * (1 + 1e-4)).astype(np.float32)).all(), what


def cells(tris):
    """p0 p1 p2 p3 of each triangle pair (2i, 2i + 1) of a tiled box."""
    t = tris.reshape(-1, 2, 3, 3)
    return np.concatenate([t[:, 0], t[:, 1, 2:3]], 1)


def radius_of(tris):
    p = tris.reshape(-1, 3).astype(np.float64)
    return float(np.abs(p - p.mean(axis=0)).max())


RAY_SETS = ((3.0, False, 1.0), (100.0, False, 1.0), (1000.0, False, 1.0), (0.0, True, 1.0), (0.0, True, 0.02))


@pytest.mark.parametrize("options", [(), ("-cl-fast-relaxed-math",)])
@pytest.mark.parametrize("mesh", ["box", "tiled", "tiled-mixed", "tiled-far", "tiled-jittered"])
def test_watertight_closed_meshes(dev, mesh, options):
    """Rays through the shared edges and corners of closed meshes of parallelograms (and of
    parallelograms next to triangles) never miss, from far outside, from inside and from
    just inside the surface."""
    rng = np.random.default_rng(15)
    if mesh == "box":
        tris = tiled_box(rng, 1)
    elif mesh == "tiled-far":  # 30 cell sizes from the origin: float32 corners close to ~1e-6 of the cell
        tris = tiled_box(rng, 4, offset=6.0)
    elif mesh == "tiled-jittered":  # cells that are parallelograms only to about PAR_CLOSURE_TOL
        tris = tiled_box(rng, 6, jitter=JITTER)
    else:
        tris = tiled_box(rng, 6)
    pairs = find_parallelograms(tris)
    assert len(pairs) >= (0.5 if mesh in ("tiled-far", "tiled-jittered") else 1.0) * (len(tris) // 2)  # others: triangles
    if mesh == "tiled-mixed":  # every third cell stays two triangles
        pairs = pairs[np.arange(len(pairs)) % 3 != 0]
    if mesh != "box":
        assert (closure_slack(cells(tris)) > 0).mean() > 0.3
    geo = GeometryBuffers.build(tris, np.zeros((0, 4), np.float32), parallelograms=pairs)
    assert geo.n_primitives == len(tris) - len(pairs)
    q = RayQueries(dev, geo, options)
    for dist_scale, inside, depth in RAY_SETS:
        o, d = quad_edge_rays(rng, cells(tris), 40_000, dist_scale, inside, depth)
        assert_watertight(q, o, d, radius_of(tris), inside, f"{mesh}, distance {dist_scale}, inside={inside} {depth}")


def _zero_slack(geo):
    """A copy of the BVH's packets with every parallelogram's closure slack set to 0."""
    prims = geo.bvh.prims.copy()
    W = geo.bvh.packet_width
    nodes = geo.bvh.nodes.reshape(-1, NODE_FLOATS)
    refs = list(nodes[:, 48:56].view(np.int32).reshape(-1)) if nodes.size else []
    if geo.bvh.root < 0:
        refs.append(geo.bvh.root)
    for ref in refs:
        if ref >= 0 or ref == EMPTY_REF:
            continue
        kind, npk, off = decode_leaf(ref)
        if kind == LEAF_PAR:
            for p in range(npk):
                prims[(off + p * PAR_ROWS + 10) * W : (off + p * PAR_ROWS + 11) * W] = 0.0
    return prims


def _leaks(q, tris, rng):
    leaks = 0
    for dist_scale, inside, depth in RAY_SETS:
        o, d = quad_edge_rays(rng, cells(tris), 60_000, dist_scale, inside, depth)
        leaks += int(np.sum(q.closest(o, d)[0] <= 0))
    return leaks


def test_closure_slack_keeps_loose_parallelograms_watertight(dev):
    """Cells whose corners miss closing by 30x PAR_CLOSURE_TOL, paired anyway (past the
    check): with their closure slack no ray leaks; without it the far edges leak. (Within
    PAR_CLOSURE_TOL the slack is below the tolerance's own margin: a guarantee, not a
    measurable difference.)"""
    rng = np.random.default_rng(16)
    tris = tiled_box(rng, 6, jitter=30 * PAR_CLOSURE_TOL)
    pairs = np.stack([np.arange(0, len(tris), 2), np.arange(1, len(tris), 2)], 1)
    assert not parallelogram_mask(tris, pairs).any()
    bvh = build_bvh(tris, None, pairs=pairs)
    geo = GeometryBuffers(
        bvh=bvh, n_triangles=len(tris), n_spheres=0, bounds_made=np.zeros((2, 3), np.float32), build_seconds=0.0, parallelograms=pairs
    )
    for dist_scale, inside, depth in RAY_SETS:
        o, d = quad_edge_rays(rng, cells(tris), 40_000, dist_scale, inside, depth)
        assert_watertight(RayQueries(dev, geo), o, d, radius_of(tris), inside, f"distance {dist_scale}, inside={inside} {depth}")
    geo.bvh.prims = _zero_slack(geo)
    leaks = _leaks(RayQueries(dev, geo), tris, rng)
    print(f"{leaks} rays leaked without the closure slack")
    assert leaks > 0


def test_watertight_test_can_fail_without_tolerance(dev):
    """TRI_TOL = 0 and no closure slack: the same checks find leaks."""
    rng = np.random.default_rng(17)
    tris = tiled_box(rng, 6)
    geo = GeometryBuffers.build(tris, np.zeros((0, 4), np.float32), parallelograms=find_parallelograms(tris))
    geo.bvh.prims = _zero_slack(geo)
    leaks = _leaks(RayQueries(dev, geo, ("-DTRI_TOL=0.0f",)), tris, rng)
    print(f"{leaks} rays leaked without the tolerance")
    assert leaks > 0


# ---- the BVH with parallelograms --------------------------------------------------------


def mixed_scene(rng, n_par=600, n_tri=600, n_sph=60):
    """Random parallelograms (as triangle pairs, half of them with the swapped winding
    (p0, p2, p1), (p0, p3, p2) that scene_compile makes for mirrored shapes, paired the
    other way round), random triangles and spheres; the triangles in random order."""
    corners = random_parallelograms(rng, n_par, spread=4.0, size=0.4)
    c = rng.uniform(-4, 4, (n_tri, 1, 3))
    lone = (c + rng.normal(scale=0.3, size=(n_tri, 3, 3))).astype(np.float32)
    flip = rng.random(n_par) < 0.5
    pt = pair_triangles(corners).reshape(n_par, 2, 3, 3)
    pt[flip] = pt[flip][:, :, [0, 2, 1]]
    tris = np.concatenate([pt.reshape(-1, 3, 3), lone])
    j = 2 * np.arange(n_par)
    pairs = np.where(flip[:, None], np.stack([j + 1, j], 1), np.stack([j, j + 1], 1))
    perm = rng.permutation(len(tris))  # pairs anywhere in the triangle list
    tris = tris[np.argsort(perm)]
    pairs = perm[pairs]
    assert parallelogram_mask(tris, pairs).all()
    sph = np.concatenate([rng.uniform(-4, 4, (n_sph, 3)), rng.uniform(0.05, 0.5, (n_sph, 1))], 1).astype(np.float32)
    return tris, pairs.astype(np.int32), sph


def test_bvh_answers_as_the_triangle_bvh(dev):
    rng = np.random.default_rng(17)
    tris, pairs, sph = mixed_scene(rng)
    with_pairs = GeometryBuffers.build(tris, sph, parallelograms=pairs)
    plain = GeometryBuffers.build(tris, sph)
    assert with_pairs.n_primitives == len(tris) - len(pairs) + len(sph)
    n = 20_000
    o = rng.uniform(-6, 6, (n, 3)).astype(np.float32)
    d = (rng.normal(size=(n, 3)) * rng.uniform(0.2, 5.0, (n, 1))).astype(np.float32)
    tmax = np.where(rng.random(n) < 0.5, 3.0e38, rng.uniform(0.1, 6.0, n)).astype(np.float32)
    a = RayQueries(dev, plain).closest(o, d, tmax)
    b = RayQueries(dev, with_pairs).closest(o, d, tmax)
    hit = a[3] != NO_HIT
    assert hit.mean() > 0.2
    # the same hits and triangles but for ties at edges (rays through a shared edge or the diagonal)
    assert np.mean((b[3] != NO_HIT) == hit) > 0.9995
    same = hit & (a[3] == b[3])
    assert same.sum() > 0.998 * hit.sum()
    np.testing.assert_allclose(b[0][same], a[0][same], rtol=1e-4, atol=1e-6)
    # the same barycentrics (up to rounding), which reproduce the hit point on the reported triangle
    tri = same & (b[3] >= 0)
    assert (tri & np.isin(b[3], pairs)).sum() > 1000
    np.testing.assert_allclose(b[1][tri], a[1][tri], atol=2e-4)
    np.testing.assert_allclose(b[2][tri], a[2][tri], atol=2e-4)
    T = tris[b[3][tri]].astype(np.float64)
    p_bary = T[:, 0] + b[1][tri, None] * (T[:, 1] - T[:, 0]) + b[2][tri, None] * (T[:, 2] - T[:, 0])
    p_ray = o[tri] + b[0][tri, None] * d[tri]
    assert np.max(np.abs(p_bary - p_ray)) < 1e-4
    occ_a = RayQueries(dev, plain).occluded(o, d, tmax)
    occ_b = RayQueries(dev, with_pairs).occluded(o, d, tmax)
    assert np.mean(occ_a == occ_b) > 0.9995
    np.testing.assert_array_equal(occ_b, b[3] != NO_HIT)


def _walk(bvh, tris, pairs, sph):
    """Structure of a BVH with parallelograms: every packet's rows, the leaf boxes, and
    which triangles (alone or in pairs) and spheres it holds."""
    W = bvh.packet_width
    seen = {"tri": [], "par": [], "sph": []}
    kinds = {LEAF_TRI: 0, LEAF_SPH: 0, LEAF_PAR: 0}

    def leaf(ref, lo, hi):
        kind, npk, off = decode_leaf(ref)
        kinds[kind] += 1
        assert off % 2 == 0
        for _ in range(npk):
            rows = {LEAF_TRI: TRI_ROWS, LEAF_SPH: SPH_ROWS, LEAF_PAR: PAR_ROWS}[kind]
            pk = bvh.prims[off * W : (off + rows) * W].reshape(rows, W)
            off += rows
            if kind == LEAF_PAR:
                ia, ib = pk[9].view(np.int32), pk[11].view(np.int32)
                seen["par"].extend({(int(x), int(y)) for x, y in zip(ia, ib, strict=False)})
                a, b = tris[ia], tris[ib]
                np.testing.assert_array_equal(pk[0:3].T, a[:, 0])
                np.testing.assert_array_equal(pk[3:6].T, a[:, 1] - a[:, 0])
                np.testing.assert_array_equal(pk[6:9].T, b[:, 2] - b[:, 0])
                np.testing.assert_array_equal(pk[10], closure_slack(np.stack([a[:, 0], a[:, 1], a[:, 2], b[:, 2]], 1)))
                pts = np.concatenate([a.reshape(-1, 3), b.reshape(-1, 3)])
            elif kind == LEAF_TRI:
                ids = pk[9].view(np.int32)
                seen["tri"].extend(np.unique(ids).tolist())
                t = tris[ids]
                np.testing.assert_array_equal(pk[0:3].T, t[:, 0])
                pts = t.reshape(-1, 3)
            else:
                ids = pk[5].view(np.int32)
                seen["sph"].extend(np.unique(ids).tolist())
                s = sph[ids]
                pts = np.concatenate([s[:, :3] - np.abs(s[:, 3:]), s[:, :3] + np.abs(s[:, 3:])])
            if lo is not None:
                assert np.all(pts >= lo) and np.all(pts <= hi)

    walk_tree(bvh, leaf)
    return seen, kinds


@pytest.mark.parametrize("max_leaf", [8, 64, 1])
def test_builder_structure(max_leaf):
    rng = np.random.default_rng(18)
    tris, pairs, sph = mixed_scene(rng, 700, 900, 100)
    bvh = build_bvh(tris, sph, pairs=pairs, max_leaf=max_leaf)
    seen, kinds = _walk(bvh, tris, pairs, sph)
    assert sorted(seen["par"]) == sorted(map(tuple, pairs.tolist()))
    paired = set(pairs.reshape(-1).tolist())
    assert sorted(seen["tri"]) == [i for i in range(len(tris)) if i not in paired]
    assert sorted(seen["sph"]) == list(range(len(sph)))
    assert bvh.stats["filled_lanes"] == len(tris) - len(pairs) + len(sph)
    assert bvh.stats["parallelograms"] == len(pairs)
    assert kinds[LEAF_TRI] and kinds[LEAF_PAR] and kinds[LEAF_SPH]


def test_a_leaf_of_both_kinds_is_split_by_kind(dev):
    """Coincident boxes (no spatial split): the leaf-sized nodes split into their
    triangles and their parallelograms, and the queries stay right."""
    square = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]], np.float32)[:, _QUAD_TRIS].reshape(-1, 3, 3)
    lone = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], np.float32)
    tris = np.concatenate([np.tile(square, (6, 1, 1)), np.tile(lone, (5, 1, 1))])
    pairs = find_parallelograms(tris)
    assert len(pairs) == 6
    geo = GeometryBuffers.build(tris, None, parallelograms=pairs)
    assert geo.bvh.stats["kind_splits"] >= 1
    seen, kinds = _walk(geo.bvh, tris, pairs, np.zeros((0, 4), np.float32))
    assert kinds[LEAF_TRI] >= 1 and kinds[LEAF_PAR] >= 1 and len(seen["tri"]) == 5 and len(seen["par"]) == 6
    rng = np.random.default_rng(21)
    o = np.concatenate([rng.uniform(-0.2, 1.2, (2000, 2)), np.full((2000, 1), 2.0)], 1).astype(np.float32)
    d = np.concatenate([rng.normal(scale=0.1, size=(2000, 2)), -np.ones((2000, 1))], 1).astype(np.float32)
    t, u, v, prim = RayQueries(dev, geo).closest(o, d)
    t0, _, _, prim0 = RayQueries(dev, GeometryBuffers.build(tris, None)).closest(o, d)
    np.testing.assert_array_equal(prim >= 0, prim0 >= 0)
    assert (prim >= 0).mean() > 0.3
    np.testing.assert_allclose(t[prim >= 0], t0[prim >= 0], rtol=1e-6)


def test_room_walls_get_a_leaf_each_in_a_large_tree(dev):
    """Beyond SMALL_TREE primitives a parallelogram costs the SAH a packet of its own, so the
    walls around a mesh are leaves of one wall each (flat boxes that the ordered traversal culls
    behind a nearer hit), not one leaf spanning the room that every ray enters first; the
    Cornell box alone (a small tree) stays one leaf. The hits are those of the triangle BVH."""
    box = cornell()
    assert _walk(build_bvh(box.triangles, None, pairs=box.parallelograms), box.triangles, box.parallelograms, None)[1][LEAF_PAR] == 1
    rng = np.random.default_rng(5)
    room, tris = room_with_random_mesh(rng)
    pairs = room.parallelograms
    assert len(pairs) == 6
    geo = GeometryBuffers.build(tris, None, parallelograms=pairs)
    seen, kinds = _walk(geo.bvh, tris, pairs, None)
    assert kinds[LEAF_PAR] == 6 and len(set(seen["par"])) == 6
    o = np.tile(np.float32([0.0, 0.0, 3.0]), (4000, 1)) + rng.normal(scale=0.3, size=(4000, 3)).astype(np.float32)
    dirs = (rng.normal(scale=0.4, size=(4000, 3)) - [0, 0, 1]).astype(np.float32)
    t, _, _, prim = RayQueries(dev, geo).closest(o, dirs)
    t0, _, _, prim0 = RayQueries(dev, GeometryBuffers.build(tris, None)).closest(o, dirs)
    hit = prim0 >= 0
    np.testing.assert_array_equal(prim >= 0, hit)
    on_mesh = hit & (prim0 >= len(room.triangles))
    assert on_mesh.mean() > 0.1 and (hit & ~on_mesh).mean() > 0.1  # the mesh and the walls are both hit
    np.testing.assert_allclose(t[hit], t0[hit], rtol=1e-5)


def test_parallelogram_input_is_checked():
    rng = np.random.default_rng(19)
    corners = random_parallelograms(rng, 4)
    tris = pair_triangles(corners)
    ok = np.array([[0, 1], [2, 3]])
    GeometryBuffers.build(tris, None, parallelograms=ok)
    bad = {
        "wrong sharing": [[1, 0]],
        "same triangle twice": [[0, 1], [2, 1]],
        "out of range": [[0, 8]],
        "not integers": np.array([[0.0, 1.0]]),
        "shape": [[0, 1, 2]],
    }
    for _what, p in bad.items():
        with pytest.raises(ValueError):
            GeometryBuffers.build(tris, None, parallelograms=np.asarray(p))
    trapezoid = tris.copy()
    trapezoid[0, 1] += 0.1 * (trapezoid[0, 1] - trapezoid[0, 0])  # p1 moved along the edge: not closing
    with pytest.raises(ValueError):
        GeometryBuffers.build(trapezoid, None, parallelograms=ok)
    assert parallelogram_mask(trapezoid, ok).tolist() == [False, True]
    assert find_parallelograms(trapezoid).tolist() == [[2, 3], [4, 5], [6, 7]]
    # the closure limit is relative to the size
    c2 = corners.astype(np.float64)
    c2[:, 2] += PAR_CLOSURE_TOL * 0.5 * (np.abs(c2[:, 1] - c2[:, 0]).sum(1) + np.abs(c2[:, 3] - c2[:, 0]).sum(1))[:, None] / 3
    assert parallelogram_mask(pair_triangles(c2.astype(np.float32)), ok).all()


# ---- the path tracer's packet traversal, and whole renders --------------------------------


@pytest.fixture(scope="module")
def packet_programs(dev):
    from tests.test_path_packets import PACKET_KERNELS

    return {
        stack: dev.program(kernels.source_from_text(PACKET_KERNELS, f"#define PT_STACK {stack}\n" if stack else ""), ("-cl-mad-enable",))
        for stack in (0, 2)
    }


def room_with_random_mesh(rng):
    """The Cornell box's compiled room (its boxes removed: walls, ceiling, light) and its triangles
    followed by 3000 small random triangles in its middle (drawn from ``rng``): the bench scenes' shape, small."""
    d = json.loads((ROOT / "examples" / "cornell-box.json").read_text())
    d["shapes"] = [s for s in d["shapes"] if s.get("type") != "box"]
    room = compile_scene(validate_scene(d))
    mesh = (rng.uniform(-0.6, 0.6, (3000, 1, 3)) + rng.normal(scale=0.03, size=(3000, 3, 3))).astype(np.float32)
    return room, np.concatenate([room.triangles, mesh])


def cornell():
    d = json.loads((ROOT / "examples" / "cornell-box.json").read_text())
    return compile_scene(validate_scene(d))


@pytest.mark.parametrize("which", ["cornell", "mixed"])
@pytest.mark.parametrize("mode,stack", [(1, 0), (0, 0), (1, 2)], ids=["packets", "per-lane", "stack-overflow"])
def test_packet_queries_match_the_core(dev, packet_programs, which, mode, stack):
    from tests.test_path_packets import packet_queries

    rng = np.random.default_rng(20)
    if which == "cornell":
        cs = cornell()
        tris, sph, pairs = cs.triangles, cs.spheres, cs.parallelograms
        assert len(pairs) == len(tris) // 2
    else:
        tris, pairs, sph = mixed_scene(rng, 150, 100, 30)
    geo = GeometryBuffers.build(tris, sph, parallelograms=pairs)
    n = 16 * 700
    scale = 0.95 if which == "cornell" else 6.0
    o = rng.uniform(-scale, scale, (n, 3)).astype(np.float32)
    d = rng.normal(size=(n, 3)).astype(np.float32)
    tmax = np.where(rng.uniform(size=n) < 0.5, 3.0e38, rng.uniform(0.1, 3.0, n)).astype(np.float32)
    mask = rng.uniform(size=n) < 0.7
    t, prim, occ = packet_queries(dev, packet_programs[stack], geo, o, d, tmax, mask, mode)
    ref_t, _, _, ref_prim = RayQueries(dev, geo).closest(o, d, tmax)
    ref_occ = RayQueries(dev, geo).occluded(o, d, tmax)
    assert (occ[~mask] == 0).all() and (t[~mask] == -1).all()
    np.testing.assert_array_equal(occ[mask], ref_occ[mask])
    hit = mask & (ref_t >= 0)
    np.testing.assert_array_equal(t[mask] >= 0, ref_t[mask] >= 0)
    np.testing.assert_allclose(t[hit], ref_t[hit], rtol=1e-5)
    assert (prim[hit] == ref_prim[hit]).mean() > 0.998


def _render(sc, pairs: bool):
    from service.imaging.assemble import FilmAccumulator
    from service.scene.tiles import tile_grid
    from worker.integrators.path import PathTracer
    from worker.render import SceneRenderer

    r = SceneRenderer(sc)
    if not pairs:
        r.geometry = GeometryBuffers.build(r.compiled.triangles, r.compiled.spheres)
        r.device_geometry = r.geometry.upload(r.device)
        r.integrator = PathTracer(
            r.device,
            sc,
            r.device_geometry.kernel_args,
            r.scene_buffers.kernel_args,
            r.compiled.camera,
            packet_mode=r.integrator.packet_mode,
        )
    acc = FilmAccumulator(sc.film)
    for t in tile_grid(sc.film):
        acc.add(r.render_tile(t))
    return acc.image().rgba, r


@pytest.mark.parametrize("packet_mode", [None, False])
def test_cornell_renders_the_same_image(packet_mode):
    from tests.test_path_packets import assert_same_image

    d = json.loads((ROOT / "examples" / "cornell-box.json").read_text())
    d["film"].update(width=48, height=48, tile_size=16)
    d["integrator"]["spp"] = 16
    sc = validate_scene(d)
    img, r = _render(sc, True)
    assert r.geometry.n_parallelograms == 18 and r.integrator.packet_mode == 1
    if packet_mode is False:
        from worker.integrators.path import PathTracer

        r.integrator = PathTracer(
            r.device, sc, r.device_geometry.kernel_args, r.scene_buffers.kernel_args, r.compiled.camera, packet_mode=False
        )
        from service.imaging.assemble import FilmAccumulator
        from service.scene.tiles import tile_grid

        acc = FilmAccumulator(sc.film)
        for t in tile_grid(sc.film):
            acc.add(r.render_tile(t))
        img = acc.image().rgba
    ref, _ = _render(sc, False)
    assert np.isfinite(img).all()
    assert_same_image(ref, img)


def test_packet_mode_counts_parallelograms_once():
    """300 rectangles are 600 triangles but 300 primitives: within PACKET_MAX_PRIMS."""
    from worker.integrators.path import PACKET_MAX_PRIMS
    from worker.render import SceneRenderer

    shapes = [
        {"type": "rectangle", "transform": [{"scale": 0.04}, {"translate": [(i % 20) * 0.1 - 1, (i // 20) * 0.1 - 0.75, 0]}]}
        for i in range(300)
    ]
    sc = validate_scene(scene(shapes, lights=[{"type": "point", "position": [0, 0, 2], "intensity": 1.0}]))
    r = SceneRenderer(sc)
    assert r.geometry.n_triangles == 600 > PACKET_MAX_PRIMS >= r.geometry.n_primitives == 300
    assert r.integrator.packet_mode == 1


# ---- scene compilation -------------------------------------------------------------------


def test_scene_compile_pairs_rectangles_quads_and_box_faces():
    shapes = [
        {"type": "rectangle"},  # tris 0, 1
        {"type": "box", "min": [0, 0, 0], "max": [1, 2, 3], "transform": [{"rotate_y": 30}, {"translate": [0.3, 0.1, -2]}]},  # 2 .. 13
        {"type": "quad", "vertices": [[0, 0, 0], [1, 0, 0], [1.5, 1, 0], [0.5, 1, 0]]},  # 14, 15: parallelogram
        {"type": "quad", "vertices": [[0, 0, 0], [1, 0, 0], [0.8, 1, 0], [0.2, 1, 0]]},  # 16, 17: trapezoid
        {"type": "quad", "vertices": [[0, 0, 0], [1, 0, 0], [1, 1, 0.3], [0, 1, 0]]},  # 18, 19: not planar
        {"type": "rectangle", "transform": [{"scale": [-1, 1, 1]}]},  # 20, 21: mirrored
        {"type": "rectangle", "flip_normals": True, "emission": [1, 1, 1]},  # 22, 23: flipped, a light
        {
            "type": "mesh",
            "vertices": [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
            "indices": [[0, 1, 2], [0, 2, 3]],
        },  # 24, 25: meshes stay triangles
    ]
    cs = compile_scene(validate_scene(scene(shapes)))
    assert len(cs.triangles) == 26
    pairs = {tuple(p) for p in cs.parallelograms.tolist()}
    # the swapped windings (mirroring transform, flip_normals) pair the other way round
    expected = {(0, 1), (14, 15), (21, 20), (23, 22)} | {(2 + 2 * f, 3 + 2 * f) for f in range(6)}
    assert pairs == expected
    assert parallelogram_mask(cs.triangles, cs.parallelograms).all()
    # lights stay per triangle
    assert cs.n_lights == 2
    geo = GeometryBuffers.build(cs.triangles, cs.spheres, parallelograms=cs.parallelograms)
    assert geo.n_primitives == 26 - len(pairs)
