"""Ray–triangle intersector (kernels/geometry/triangle_intersector_moeller.cl) on PoCL
against a float64 reference: random rays, grazing rays, watertightness on closed
meshes, degenerate triangles, and the rounding-error margin of the tolerance."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_kernels import (
    bumpy_closed_mesh,
    device,
    icosphere,
    random_unit,
    ref_triangles,
    run_pairs,
)

from worker.geometry import GeometryBuffers, RayQueries

TRI_TOL = 1.5e-7  # kernels/geometry/triangle_intersector_moeller.cl


@pytest.fixture(scope="module")
def dev():
    return device()


def random_triangles(rng, n, spread=2.0, size=0.5):
    c = rng.uniform(-spread, spread, (n, 1, 3))
    return (c + rng.normal(scale=size, size=(n, 3, 3))).astype(np.float32)


def test_random_rays_match_float64(dev):
    rng = np.random.default_rng(1)
    tris = random_triangles(rng, 300)
    n = 1500
    o = rng.uniform(-4, 4, (n, 3)).astype(np.float32)
    # aim half of the rays at triangles so that there are many hits
    tgt = tris[rng.integers(0, len(tris), n)].mean(axis=1) + rng.normal(scale=0.2, size=(n, 3))
    d = np.where(rng.random((n, 1)) < 0.5, tgt - o, rng.normal(size=(n, 3))).astype(np.float32)
    d *= rng.uniform(0.2, 5.0, (n, 1)).astype(np.float32)  # unnormalised directions
    res = run_pairs(dev, "tri", tris, o, d)
    t_ref, u_ref, v_ref, hit_ref, margin, cos = ref_triangles(o, d, tris)
    hit = res["t"] > 0
    # the tolerance only matters within ~1e-4 of an edge (in barycentric units)
    clear = np.abs(margin) > 1e-4
    assert hit_ref.sum() > 2_000
    assert np.array_equal(hit[clear], hit_ref[clear])
    assert np.array_equal(res["any"], hit)
    both = hit & hit_ref
    np.testing.assert_allclose(res["t"][both], t_ref[both], rtol=2e-5, atol=1e-6)
    good = both & (cos > 0.05)
    np.testing.assert_allclose(res["u"][good], u_ref[good], atol=2e-5)
    np.testing.assert_allclose(res["v"][good], v_ref[good], atol=2e-5)
    assert np.all(res["prim"][hit] == np.nonzero(hit)[1])


def test_tmax_bounds_the_hit(dev):
    rng = np.random.default_rng(2)
    tris = random_triangles(rng, 100, spread=1.0)
    n = 800
    o = rng.uniform(-3, 3, (n, 3)).astype(np.float32)
    d = (tris[rng.integers(0, len(tris), n)].mean(axis=1) - o).astype(np.float32)
    t_ref = ref_triangles(o, d, tris)[0]
    tmax = np.float32(0.7)
    res = run_pairs(dev, "tri", tris, o, d, tmax=tmax)
    far = np.isfinite(t_ref) & (np.abs(t_ref - tmax) > 1e-4)
    assert np.array_equal((res["t"] > 0)[far], (t_ref < tmax)[far])
    assert np.array_equal(res["any"][far], (t_ref < tmax)[far])
    assert np.all(res["t"][res["t"] > 0] < tmax)


def test_grazing_rays(dev):
    """Rays at 1e-4 .. 0.1 rad to the plane of a (rotated, offset) triangle hit inside
    it with t accurate to float rounding / angle; rays in the plane never hit, no NaN."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    R = Rotation.random(random_state=3).as_matrix()
    off = np.array([3.0, -2.0, 1.5])
    tri = (np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0]], np.float64) @ R.T + off).astype(np.float32)[None]
    n = 4000
    b = rng.uniform(0.1, 0.45, (n, 2))  # targets well inside the triangle
    target = np.stack([b[:, 0] * 2, b[:, 1] * 2, np.zeros(n)], 1)
    ang = 10.0 ** rng.uniform(-4, -1, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    d = np.stack([np.cos(phi) * np.cos(ang), np.sin(phi) * np.cos(ang), -np.sin(ang)], 1)
    o = ((target - d * rng.uniform(0.5, 5.0, (n, 1))) @ R.T + off).astype(np.float32)
    d = (d @ R.T).astype(np.float32)
    res = run_pairs(dev, "tri", tri, o, d)
    t_ref = ref_triangles(o, d, tri)[0][:, 0]
    assert np.all(np.isfinite(t_ref))
    assert np.all(res["t"][:, 0] > 0)
    # the hit point slides along the plane by rounding / angle: relative t error x angle ~ ulp
    rel = np.abs(res["t"][:, 0] - t_ref) / t_ref
    assert np.max(rel * ang) < 5e-7
    # exactly in the plane z = 0 of an axis-aligned triangle: no hit, nothing NaN
    flat = np.array([[[0, 0, 0], [2, 0, 0], [0, 2, 0]]], np.float32)
    o2 = np.concatenate([rng.uniform(-1, 3, (500, 2)), np.zeros((500, 1))], 1).astype(np.float32)
    d2 = np.concatenate([rng.normal(size=(500, 2)), np.zeros((500, 1))], 1).astype(np.float32)
    res2 = run_pairs(dev, "tri", flat, o2, d2)
    assert not res2["any"].any() and np.all(res2["t"] == -1)
    assert np.all(np.isfinite(res2["raw"]))


def test_degenerate_triangles_never_hit(dev):
    rng = np.random.default_rng(4)
    p = rng.uniform(-1, 1, (200, 3))
    q = rng.uniform(-1, 1, (200, 3))
    s = rng.uniform(-0.5, 1.5, (200, 1))
    degenerate = np.concatenate(
        [
            np.stack([p, p, p], 1),  # a point
            np.stack([p, p, q], 1),  # repeated vertex
            np.stack([p, q, p + s * (q - p)], 1),  # collinear
            np.stack([p, q, q], 1),
        ]
    ).astype(np.float32)
    n = 400
    # rays aimed at points on the degenerate segments, from random origins
    k = rng.integers(0, len(degenerate), n)
    w = rng.random((n, 1))
    aim = degenerate[k, 0] * w + degenerate[k, 1] * (1 - w)
    o = rng.uniform(-3, 3, (n, 3)).astype(np.float32)
    d = (aim - o).astype(np.float32)
    res = run_pairs(dev, "tri", degenerate, o, d)
    assert not (res["t"] > 0).any()
    assert not res["any"].any()
    assert np.all(np.isfinite(res["t"])) and np.all(np.isfinite(res["u"])) and np.all(np.isfinite(res["v"]))


def test_tolerance_bounds_the_rounding_error_with_margin(dev):
    """The edge tests are watertight because tol bounds the float32 error of the
    unnormalised barycentrics. Measure that error on the device (origins up to 1e4
    triangle sizes away, unnormalised directions) and require a 2x margin."""
    rng = np.random.default_rng(5)
    worst = 0.0
    for dist in (1.0, 30.0, 1e3, 1e4):
        tris = random_triangles(rng, 64, spread=5.0, size=1.0)
        n = 1000
        tgt = rng.uniform(-5, 5, (n, 3))
        dirn = random_unit(rng, n)
        o = (tgt - dirn * dist).astype(np.float32)
        d = (dirn * rng.uniform(0.1, 10, (n, 1))).astype(np.float32)
        raw = run_pairs(dev, "tri", tris, o, d)["raw"]
        O, Dd = o.astype(np.float64)[:, None], d.astype(np.float64)[:, None]
        T = tris.astype(np.float64)
        v0, e1, e2 = T[None, :, 0], T[None, :, 1] - T[None, :, 0], T[None, :, 2] - T[None, :, 0]
        P = np.cross(Dd, e2)
        det = np.sum(e1 * P, -1)
        S = O - v0
        uu = np.sum(S * P, -1)
        vv = np.sum(Dd * np.cross(S, e1), -1)
        sgn = np.where(det < 0, -1.0, 1.0)
        uu, vv, det = uu * sgn, vv * sgn, det * sgn
        ww = det - uu - vv
        ok = raw[..., 2] > 0  # lanes where the device's det sign agrees (all but ~degenerate)
        tol = raw[..., 3].astype(np.float64)
        err = np.maximum.reduce(
            [
                np.abs(raw[..., 0] - uu),
                np.abs(raw[..., 1] - vv),
                np.abs(raw[..., 2] - raw[..., 0] - raw[..., 1] - ww),
            ]
        )
        worst = max(worst, float(np.max((err / tol)[ok & (np.sign(det) > 0)])))
    print(f"largest rounding error: {worst:.3f} of the tolerance")
    assert 0.01 < worst < 0.5, f"rounding error reached {worst:.3f} of the tolerance"


def _closed_mesh_rays(rng, tris, n, dist_scale, inside):
    """Rays aimed exactly at vertices and at points of edges of a closed mesh."""
    verts = tris.reshape(-1, 3)
    k = rng.integers(0, len(tris), n)
    e = rng.integers(0, 3, n)
    a = tris[k, e].astype(np.float64)
    b = tris[k, (e + 1) % 3].astype(np.float64)
    s = np.where(rng.random(n) < 0.3, 0.0, rng.random(n))  # 30 % vertices, others edges
    aim = (a + s[:, None] * (b - a)).astype(np.float32)
    center = verts.mean(axis=0)
    if inside:
        o = center + rng.uniform(-0.3, 0.3, (n, 3))
    else:
        o = center + random_unit(rng, n) * dist_scale * rng.uniform(1.0, 3.0, (n, 1))
    o = o.astype(np.float32)
    return o, (aim - o).astype(np.float32)


@pytest.mark.parametrize("options", [(), ("-cl-fast-relaxed-math",)])
@pytest.mark.parametrize("mesh", ["icosphere", "bumpy"])
def test_watertight_closed_mesh(dev, mesh, options):
    """Rays through shared edges and vertices of a closed mesh never miss, from far
    outside (up to 3000 radii: triangles of 1e-4 of the distance) and from inside,
    also when the including program is built with fast math."""
    rng = np.random.default_rng(6)
    tris = icosphere(3) if mesh == "icosphere" else bumpy_closed_mesh(3)
    q = RayQueries(dev, GeometryBuffers.build(tris, np.zeros((0, 4), np.float32)), options)
    for dist_scale, inside in ((3.0, False), (100.0, False), (1000.0, False), (0.0, True)):
        o, d = _closed_mesh_rays(rng, tris, 60_000, dist_scale, inside)
        t, _, _, prim = q.closest(o, d)
        assert np.all(t > 0), f"{np.sum(t <= 0)} rays leaked (distance {dist_scale}, inside={inside})"
        assert np.all(t <= 1.0 + 1e-5)  # never beyond the aimed point
        occ = q.occluded(o, d, np.float32(1.0 + 1e-4))
        assert occ.all()


def test_watertight_test_can_fail_without_tolerance(dev):
    """The same check with the tolerance switched off finds leaks: the test has teeth."""
    rng = np.random.default_rng(7)
    tris = bumpy_closed_mesh(3)
    q = RayQueries(dev, GeometryBuffers.build(tris, np.zeros((0, 4), np.float32)), options=("-DTRI_TOL=0.0f",))
    leaks = 0
    for dist_scale in (100.0, 1000.0):
        o, d = _closed_mesh_rays(rng, tris, 60_000, dist_scale, False)
        leaks += int(np.sum(q.closest(o, d)[0] <= 0))
    assert leaks > 0
