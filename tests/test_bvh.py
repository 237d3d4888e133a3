"""The BVH (worker/bvh, kernels/geometry/bvh_traverse.cl) through scene_intersect and
scene_occluded: closest hit and any hit against brute force on triangles + spheres,
empty scenes, the stack-overflow (revisit) path, pathological builds, and the
structure the builder writes."""

from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_kernels import closest_of, device, random_unit, ref_spheres, ref_triangles

from worker.bvh.build import EMPTY_REF, NODE_FLOATS, SPH_ROWS, TRI_ROWS, build_bvh, decode_leaf
from worker.geometry import GeometryBuffers, RayQueries

NO_HIT = np.iinfo(np.int32).min
EDGE = 1e-4  # barycentric / tangency margin below which the tolerance may decide


@pytest.fixture(scope="module")
def dev():
    return device()


def random_scene(rng, n_tri, n_sph):
    c = rng.uniform(-4, 4, (n_tri, 1, 3))
    tris = (c + rng.normal(scale=0.3, size=(n_tri, 3, 3))).astype(np.float32)
    sph = np.concatenate([rng.uniform(-4, 4, (n_sph, 3)), rng.uniform(0.05, 0.6, (n_sph, 1))], 1).astype(np.float32)
    return tris, sph


def _reference_block(o, d, tris, sph):
    parts, clear_parts = [], []
    if len(tris):
        t, _, _, _, margin, _ = ref_triangles(o, d, tris)
        parts.append(t)
        clear_parts.append(np.abs(margin) > EDGE)
    if len(sph):
        t, line, orad = ref_spheres(o, d, sph)
        parts.append(t)
        clear_parts.append((np.abs(line - 1) > EDGE) & (np.abs(orad - 1) > EDGE))
    ts = np.concatenate(parts, 1)
    ambiguous = ~np.concatenate(clear_parts, 1)
    idx, best, second = closest_of(ts)
    prim = np.where(idx < len(tris), idx, -(idx - len(tris)) - 1)
    # not clear: an ambiguous primitive near or in front of the best hit, or an
    # ambiguous miss (the tolerance could make it a hit anywhere)
    clear = ~(ambiguous & ((ts <= best[:, None] * (1 + 1e-3) + 1e-6) | ~np.isfinite(ts))).any(axis=1)
    return prim, best, second, clear


def reference(o, d, tris, sph, block=128):
    """Per ray: brute-force best (prim, t), the runner-up t, and whether the ray is 'clear'
    (no primitive near its best hit is within EDGE of an edge, tangency or its surface)."""
    out = [_reference_block(o[i : i + block], d[i : i + block], tris, sph) for i in range(0, len(o), block)]
    return tuple(np.concatenate(x) for x in zip(*out, strict=False))


@pytest.fixture(scope="module")
def mixed():
    """A random scene of 3000 triangles and 200 spheres, rays, and the brute-force answers."""
    rng = np.random.default_rng(21)
    tris, sph = random_scene(rng, 3000, 200)
    o, d = rays_into(rng, 3000)
    return tris, sph, o, d, reference(o, d, tris, sph)


def rays_into(rng, n, scale=6.0):
    o = rng.uniform(-scale, scale, (n, 3)).astype(np.float32)
    d = rng.normal(size=(n, 3)) * rng.uniform(0.2, 5.0, (n, 1))
    return o, d.astype(np.float32)


@pytest.mark.parametrize("options", [(), ("-cl-fast-relaxed-math",), ("-cl-mad-enable",)])
def test_closest_hit_matches_brute_force(dev, mixed, options):
    tris, sph, o, d, (ref_prim, best, second, clear) = mixed
    q = RayQueries(dev, GeometryBuffers.build(tris, sph), options)
    t, u, v, prim = q.closest(o, d)
    hit_ref = np.isfinite(best)
    assert hit_ref.sum() > 800 and (~hit_ref).sum() > 300 and clear.mean() > 0.9
    hit = prim != NO_HIT
    assert np.array_equal(hit[clear], hit_ref[clear])
    both = clear & hit & hit_ref
    np.testing.assert_allclose(t[both], best[both], rtol=2e-5)
    distinct = both & (second > best * (1 + 1e-4))
    assert np.array_equal(prim[distinct], ref_prim[distinct])
    # barycentrics reproduce the hit point
    tri_hit = both & (prim >= 0)
    T = tris[prim[tri_hit]].astype(np.float64)
    p_bary = T[:, 0] + u[tri_hit, None] * (T[:, 1] - T[:, 0]) + v[tri_hit, None] * (T[:, 2] - T[:, 0])
    p_ray = o[tri_hit] + t[tri_hit, None] * d[tri_hit]
    assert np.max(np.abs(p_bary - p_ray)) < 1e-4
    # spheres report u = v = 0
    assert np.all(u[hit & (prim < 0)] == 0) and np.all(v[hit & (prim < 0)] == 0)


def test_any_hit_matches_brute_force(dev, mixed):
    tris, sph, o, d, (_, best, _, clear) = mixed
    rng = np.random.default_rng(22)
    q = RayQueries(dev, GeometryBuffers.build(tris, sph))
    tmax = rng.uniform(0.0, 3.0, len(o)).astype(np.float32)
    occ = q.occluded(o, d, tmax)
    sure = clear & (np.abs(best - tmax) > 1e-4 * np.maximum(tmax, 1e-3))
    assert occ[sure].sum() > 500 and (~occ[sure]).sum() > 500
    assert np.array_equal(occ[sure], (best < tmax)[sure])
    # consistent with closest hit on every ray
    t, _, _, prim = q.closest(o, d, tmax)
    assert np.array_equal(occ, prim != NO_HIT)
    assert np.all(t[prim != NO_HIT] < tmax[prim != NO_HIT])


@pytest.mark.parametrize("n_tri,n_sph", [(0, 0), (1, 0), (0, 1), (5, 0), (0, 7), (1, 1), (400, 0), (0, 400)])
def test_small_and_empty_scenes(dev, n_tri, n_sph):
    rng = np.random.default_rng(23 + n_tri + n_sph)
    tris, sph = random_scene(rng, n_tri, n_sph)
    geo = GeometryBuffers.build(tris, sph)
    assert geo.n_triangles == n_tri and geo.n_spheres == n_sph
    assert geo.is_empty == (n_tri + n_sph == 0)
    q = RayQueries(dev, geo)
    # aim at the primitives so that small scenes get hits too
    n = 2000
    targets = np.concatenate([tris.mean(axis=1), sph[:, :3]]) if n_tri + n_sph else np.zeros((1, 3))
    o = rng.uniform(-6, 6, (n, 3)).astype(np.float32)
    d = (targets[rng.integers(0, len(targets), n)] + rng.normal(scale=0.2, size=(n, 3)) - o).astype(np.float32)
    t, _, _, prim = q.closest(o, d)
    occ = q.occluded(o, d)
    if n_tri + n_sph == 0:
        assert np.all(prim == NO_HIT) and not occ.any()
        np.testing.assert_array_equal(geo.bounds, np.zeros((2, 3)))
        return
    ref_prim, best, second, clear = reference(o, d, tris, sph)
    hit = prim != NO_HIT
    assert np.isfinite(best).sum() > 100
    assert np.array_equal(hit[clear], np.isfinite(best)[clear])
    assert np.array_equal(occ, hit)
    sel = clear & hit & (second > best * (1 + 1e-4))
    assert np.array_equal(prim[sel], ref_prim[sel])
    lo, hi = geo.bounds
    pts = np.concatenate([tris.reshape(-1, 3), sph[:, :3] - sph[:, 3:], sph[:, :3] + sph[:, 3:]])
    assert np.all(pts >= lo) and np.all(pts <= hi)


def test_degenerate_rays(dev):
    """Zero direction and tmax <= 0 give no hit; axis-parallel directions work."""
    rng = np.random.default_rng(24)
    tris, sph = random_scene(rng, 500, 50)
    q = RayQueries(dev, GeometryBuffers.build(tris, sph))
    o = rng.uniform(-6, 6, (300, 3)).astype(np.float32)
    assert np.all(q.closest(o, np.zeros((300, 3), np.float32))[3] == NO_HIT)
    assert not q.occluded(o, rng.normal(size=(300, 3)).astype(np.float32), np.float32(0.0)).any()
    d = np.zeros((300, 3), np.float32)
    d[np.arange(300), rng.integers(0, 3, 300)] = rng.choice([-1.0, 1.0], 300)
    t, _, _, prim = q.closest(o, d)
    ref_prim, best, second, clear = reference(o, d, tris, sph)
    hit = prim != NO_HIT
    assert np.array_equal(hit[clear], np.isfinite(best)[clear])
    np.testing.assert_allclose(t[clear & hit], best[clear & hit], rtol=2e-5)


def overlapping_scene(rng, n=2000):
    """Large triangles all through the same region: every ray enters most boxes."""
    c = rng.normal(scale=0.2, size=(n, 1, 3))
    return (c + rng.normal(scale=3.0, size=(n, 3, 3))).astype(np.float32)


@pytest.mark.parametrize("limit", [1, 3])
def test_stack_overflow_path_gives_the_same_hits(dev, limit):
    """With BVH_PUSH_LIMIT forced tiny, nearly every node goes through the 'revisit'
    entries that keep the stack from overflowing; results must not change."""
    rng = np.random.default_rng(25)
    tris = overlapping_scene(rng, 1000)
    _, sph = random_scene(rng, 0, 100)
    geo = GeometryBuffers.build(tris, sph)
    normal = RayQueries(dev, geo)
    forced = RayQueries(dev, geo, (f"-DBVH_PUSH_LIMIT={limit}",))
    o, d = rays_into(rng, 2000, scale=3.0)
    a = normal.closest(o, d)
    b = forced.closest(o, d)
    assert (a[3] != NO_HIT).mean() > 0.9
    np.testing.assert_array_equal(a[3], b[3])
    np.testing.assert_array_equal(a[0], b[0])
    tmax = rng.uniform(0, 2, 2000).astype(np.float32)
    np.testing.assert_array_equal(normal.occluded(o, d, tmax), forced.occluded(o, d, tmax))
    ref_prim, best, second, clear = reference(o, d, tris, sph)
    sel = clear & (second > best * (1 + 1e-4))
    assert np.array_equal(b[3][sel], np.where(np.isfinite(best), ref_prim, NO_HIT)[sel])


def test_pathological_build_stays_shallow_and_correct(dev):
    """Geometrically growing triangles (SAH peels them off one by one) and many
    coincident ones: the depth cap (median splits) keeps the tree within the stack bound."""
    rng = np.random.default_rng(26)
    k = np.arange(3000)
    x = 1.004**k
    base = np.stack([x, np.zeros_like(x), np.zeros_like(x)], 1)[:, None, :]
    shape = np.array([[0, 0, 0], [0.5, 1, 0], [0.5, 0, 1]])[None] * (0.3 * x)[:, None, None]
    grow = (base + shape).astype(np.float32)
    same = np.repeat(np.array([[[0, 0, 5], [1, 0, 5], [0, 1, 5]]], np.float32), 2000, axis=0)
    tris = np.concatenate([grow, same])
    geo = GeometryBuffers.build(tris, np.zeros((0, 4), np.float32))
    st = geo.bvh.stats
    assert st["bvh2_depth_triangles"] <= 38 and st["max_wide_depth"] <= 40
    q = RayQueries(dev, geo)
    o = np.concatenate([rng.uniform(0, 1.004**3000, (1500, 1)), rng.uniform(-3, 3, (1500, 2))], 1).astype(np.float32)
    d = random_unit(rng, 1500).astype(np.float32)
    t, _, _, prim = q.closest(o, d)
    ref_prim, best, second, clear = reference(o, d, tris, np.zeros((0, 4), np.float32))
    hit = prim != NO_HIT
    assert np.isfinite(best).sum() > 50
    assert np.array_equal(hit[clear], np.isfinite(best)[clear])
    np.testing.assert_allclose(t[clear & hit], best[clear & hit], rtol=2e-5)


def _walk(bvh, tris, sph):
    """Check the builder's output structurally; returns the primitive ids found per kind."""
    W = bvh.packet_width
    nodes = bvh.nodes.reshape(-1, NODE_FLOATS)
    children = nodes[:, 48:56].view(np.int32)
    seen = {0: [], 1: []}

    def leaf(ref, lo, hi):
        kind, npk, off = decode_leaf(ref)
        rows = TRI_ROWS if kind == 0 else SPH_ROWS
        for p in range(npk):
            pk = bvh.prims[(off + p * rows) * W : (off + (p + 1) * rows) * W].reshape(rows, W)
            ids = pk[rows - 1].view(np.int32)
            seen[kind].extend(np.unique(ids).tolist())
            if kind == 0:
                t = tris[ids]
                np.testing.assert_array_equal(pk[0:3].T, t[:, 0])
                np.testing.assert_array_equal(pk[3:6].T, t[:, 1] - t[:, 0])
                np.testing.assert_array_equal(pk[6:9].T, t[:, 2] - t[:, 0])
                pts = t.reshape(-1, 3)
            else:
                s = sph[ids]
                np.testing.assert_array_equal(pk[0:4].T, np.concatenate([s[:, :3], np.abs(s[:, 3:])], 1))
                pts = np.concatenate([s[:, :3] - np.abs(s[:, 3:]), s[:, :3] + np.abs(s[:, 3:])])
            if lo is not None:
                assert np.all(pts >= lo) and np.all(pts <= hi)

    def node(i, depth):
        assert depth <= 40
        for c in range(8):
            ref = int(children[i, c])
            if ref == EMPTY_REF:
                continue
            lo = nodes[i, [c, 16 + c, 32 + c]]
            hi = nodes[i, [8 + c, 24 + c, 40 + c]]
            assert np.all(lo <= hi)
            if ref >= 0:
                sub = nodes[ref]
                valid = children[ref] != EMPTY_REF
                for a in range(3):
                    assert np.all(sub[16 * a : 16 * a + 8][valid] >= lo[a])
                    assert np.all(sub[16 * a + 8 : 16 * a + 16][valid] <= hi[a])
                node(ref, depth + 1)
            else:
                leaf(ref, lo, hi)

    if bvh.root >= 0:
        node(bvh.root, 1)
    elif bvh.root != EMPTY_REF:
        leaf(bvh.root, None, None)
    return seen


@pytest.mark.parametrize("n_tri,n_sph", [(5000, 0), (0, 3000), (2000, 500), (3, 0)])
def test_builder_structure(n_tri, n_sph):
    rng = np.random.default_rng(27)
    tris, sph = random_scene(rng, n_tri, n_sph)
    sph[::3, 3] *= -1  # negative radii are taken by magnitude
    bvh = build_bvh(tris, sph)
    seen = _walk(bvh, tris, sph)
    assert sorted(seen[0]) == list(range(n_tri))
    assert sorted(seen[1]) == list(range(n_sph))
    assert bvh.stats["filled_lanes"] == n_tri + n_sph


def test_builder_rejects_bad_input():
    with pytest.raises(ValueError):
        build_bvh(np.full((4, 3, 3), np.nan, np.float32))
    with pytest.raises(ValueError):
        build_bvh(np.zeros((4, 3, 2), np.float32))
    with pytest.raises(ValueError):
        build_bvh(np.zeros((0, 3, 3), np.float32), np.array([[0, 0, 0, np.inf]], np.float32))


def test_build_is_compiled_and_fast():
    """A regression guard for the 1M-triangle target (bench/rays.py measures that)."""
    rng = np.random.default_rng(28)
    tris, _ = random_scene(rng, 200_000, 0)
    t0 = time.perf_counter()
    geo = GeometryBuffers.build(tris, np.zeros((0, 4), np.float32))
    assert time.perf_counter() - t0 < 2.5
    assert geo.build_seconds > 0 and geo.bvh.stats["packets"] >= 200_000 // 8


def test_kernel_args_match_geometry_params(dev):
    import pyopencl as cl

    import kernels

    geo = GeometryBuffers.build(np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], np.float32), np.zeros((0, 4), np.float32))
    args = geo.upload(dev).kernel_args
    assert [type(a) for a in args] == [cl.Buffer, cl.Buffer, cl.Buffer, np.int32, np.int32, np.int32]  # nodes, prims, masks
    src = kernels.source("geometry/scene_intersect.cl")
    assert "__global const float* restrict geom_nodes" in src and "int geom_n_spheres" in src


def test_parallel_build_is_bit_identical_to_one_thread():
    """The threads build the top levels' bins over slices and the subtrees in parallel:
    the buffers (and statistics) must not depend on the thread count. Big enough that
    both parallel phases run (nodes of >= 65536 refs bin over slices); with spheres
    and parallelogram pairs so that both trees and both leaf kinds are built."""
    rng = np.random.default_rng(31)
    tris, sph = random_scene(rng, 300_000, 140_000)
    tris[:1000] = tris[:1]  # a pile of coincident triangles: forced median splits
    pairs = rng.permutation(len(tris))[:40_000].reshape(-1, 2).astype(np.int32)
    one = build_bvh(tris, sph, pairs=pairs, threads=1)
    assert one.stats["forced_median_splits"] > 0 and one.stats["parallelograms"] == len(pairs)
    for threads in (2, 3, 8):
        many = build_bvh(tris, sph, pairs=pairs, threads=threads)
        assert many.root == one.root
        assert many.nodes.tobytes() == one.nodes.tobytes()
        assert many.prims.tobytes() == one.prims.tobytes()
        assert many.stats == one.stats
    with pytest.raises(ValueError, match="threads"):
        build_bvh(tris[:10], threads=0)
