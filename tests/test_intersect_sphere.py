"""Ray–sphere intersector (kernels/geometry/sphere_intersector.cl) on PoCL against a
float64 reference: random rays, rays starting on the surface (outward and inward),
tangent rays, spheres far from the origin, origins inside."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_kernels import device, random_unit, ref_spheres, run_pairs

from worker.geometry import GeometryBuffers, RayQueries


@pytest.fixture(scope="module")
def dev():
    return device()


def test_random_rays_match_float64(dev):
    rng = np.random.default_rng(11)
    sph = np.concatenate([rng.uniform(-3, 3, (64, 3)), rng.uniform(0.05, 1.0, (64, 1))], 1).astype(np.float32)
    n = 2000
    o = rng.uniform(-5, 5, (n, 3)).astype(np.float32)
    aim = sph[rng.integers(0, len(sph), n), :3] + rng.normal(scale=0.5, size=(n, 3))
    d = np.where(rng.random((n, 1)) < 0.6, aim - o, rng.normal(size=(n, 3)))
    d = (d * rng.uniform(0.1, 10, (n, 1))).astype(np.float32)
    res = run_pairs(dev, "sph", sph, o, d)
    t_ref, line, orad = ref_spheres(o, d, sph)
    hit_ref = np.isfinite(t_ref)
    hit = res["t"] > 0
    clear = (np.abs(line - 1) > 1e-4) & (np.abs(orad - 1) > 1e-4)
    assert hit_ref.sum() > 2_000 and (~hit_ref).sum() > 50_000
    assert np.array_equal(hit[clear], hit_ref[clear])
    assert np.array_equal(res["any"], hit)
    both = hit & hit_ref & clear
    # in world units: relative 1e-5 of the distance plus float32 rounding of the coordinates
    dn = np.linalg.norm(d, axis=1)[:, None].repeat(len(sph), 1)[both]
    err = np.abs(res["t"][both] - t_ref[both]) * dn
    assert np.all(err <= 1e-5 * t_ref[both] * dn + 1e-6)
    assert np.all(res["prim"][hit] == -np.nonzero(hit)[1] - 1)
    inside = orad < 1 - 1e-4
    assert inside.sum() > 100 and np.all(hit[inside])  # from inside: always the far side


@pytest.mark.parametrize("radius,center_scale", [(0.01, 0.0), (0.01, 10.0), (1.0, 0.0), (1.0, 1e3), (50.0, 0.0), (50.0, 3e4)])
def test_rays_starting_on_the_surface(dev, radius, center_scale):
    """Origin = c + r n in float32. Outward: no self-hit. Inward at angle θ to -n:
    the far hit at distance 2 r cos θ."""
    rng = np.random.default_rng(12)
    c = (rng.uniform(-1, 1, 3) * center_scale).astype(np.float32)
    sph = np.array([[*c, radius]], np.float32)
    n = 3000
    nrm = random_unit(rng, n)
    o = (c + radius * nrm).astype(np.float32)
    w = random_unit(rng, n)
    w = np.where(np.sum(w * nrm, 1, keepdims=True) < 0, -w, w)  # outward hemisphere
    cos_out = np.sum(w * nrm, 1)
    # the float32 origin is off the surface by up to ~4 ulp(|c| + r): a grazing inward ray
    # from there may genuinely miss, so keep angles well above sqrt(that / r)
    rel_off = 4 * 2.0**-24 * (np.abs(c).max() + radius) / radius
    keep = cos_out > max(1e-3, 3 * np.sqrt(2 * rel_off))
    scale = rng.uniform(0.1, 10, (n, 1))
    out = run_pairs(dev, "sph", sph, o[keep], (w * scale)[keep].astype(np.float32))
    assert not (out["t"] > 0).any() and not out["any"].any()

    d_in = (-w * scale).astype(np.float32)
    res = run_pairs(dev, "sph", sph, o[keep], d_in[keep])
    assert np.all(res["t"] > 0)
    # float64 far root from the float32 origin actually used (it is only near the surface)
    f = o[keep].astype(np.float64) - c
    dd = d_in[keep].astype(np.float64)
    a, b = np.sum(dd * dd, 1), np.sum(f * dd, 1)
    disc = b * b - a * (np.sum(f * f, 1) - np.float64(radius) ** 2)
    t_ref = np.where(disc >= 0, (-b + np.sqrt(np.maximum(disc, 0))) / a, np.inf)
    expect = 2 * radius * cos_out[keep] / np.linalg.norm(d_in[keep], axis=1)
    # position error: float32 rounding of coordinates ~ |c| + r
    pos_err = 4 * np.float32(2.0**-24) * (np.abs(c).max() + radius) / np.linalg.norm(d_in[keep], axis=1)
    tol = np.maximum(2e-5 * expect, pos_err / np.maximum(cos_out[keep], 1e-3))
    assert np.all(np.abs(res["t"][:, 0] - expect) <= tol + 1e-6 * expect)
    finite = np.isfinite(t_ref)
    assert np.all(np.abs(res["t"][finite, 0] - t_ref[finite]) <= tol[finite] + 1e-6 * expect[finite])


def test_tangent_rays(dev):
    """Lines passing at (1 ± 1e-3) r from the centre: hit exactly when inside."""
    rng = np.random.default_rng(13)
    n = 4000
    c = rng.uniform(-10, 10, (n, 3))
    r = rng.uniform(0.1, 5, n)
    axis = random_unit(rng, n)
    perp = np.cross(axis, random_unit(rng, n))
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    k = np.where(rng.random(n) < 0.5, 1 - 1e-3, 1 + 1e-3)
    o = c + perp * (r * k)[:, None] - axis * rng.uniform(2, 20, (n, 1)) * r[:, None]
    hits = []
    for i in range(0, n, 500):  # one sphere per ray: pair kernel on the diagonal
        s = np.concatenate([c[i : i + 500], r[i : i + 500, None]], 1).astype(np.float32)
        res = run_pairs(dev, "sph", s, o[i : i + 500].astype(np.float32), axis[i : i + 500].astype(np.float32))
        hits.append(np.diag(res["t"]) > 0)
    assert np.array_equal(np.concatenate(hits), k < 1)


def test_spheres_far_from_the_origin(dev):
    rng = np.random.default_rng(14)
    base = np.array([1.0e4, -2.0e4, 5.0e3])
    sph = np.concatenate([base + rng.uniform(-50, 50, (32, 3)), rng.uniform(1, 10, (32, 1))], 1).astype(np.float32)
    n = 1500
    o = (base + rng.uniform(-80, 80, (n, 3))).astype(np.float32)
    aim = sph[rng.integers(0, len(sph), n), :3] + rng.normal(scale=3, size=(n, 3))
    d = (aim - o).astype(np.float32)
    res = run_pairs(dev, "sph", sph, o, d)
    t_ref, line, orad = ref_spheres(o, d, sph)
    hit_ref = np.isfinite(t_ref)
    clear = (np.abs(line - 1) > 1e-3) & (np.abs(orad - 1) > 1e-3)
    assert hit_ref[clear].sum() > 1000
    assert np.array_equal((res["t"] > 0)[clear], hit_ref[clear])
    both = (res["t"] > 0) & hit_ref & clear
    # absolute error of a float32 coordinate near 2e4 is ~1e-3: compare in world units
    err = np.abs(res["t"] - t_ref)[both] * np.linalg.norm(d, axis=1, keepdims=True).repeat(len(sph), 1)[both]
    assert err.max() < 0.02


def test_spheres_through_the_bvh_from_their_surface(dev):
    """The on-surface rules hold through scene_intersect with thousands of spheres."""
    rng = np.random.default_rng(15)
    m = 3000
    sph = np.concatenate([rng.uniform(-20, 20, (m, 3)), rng.uniform(0.05, 0.5, (m, 1))], 1).astype(np.float32)
    q = RayQueries(dev, GeometryBuffers.build(np.zeros((0, 3, 3), np.float32), sph))
    n = 20000
    k = rng.integers(0, m, n)
    nrm = random_unit(rng, n)
    o = (sph[k, :3] + sph[k, 3:] * nrm).astype(np.float32)
    w = random_unit(rng, n)
    w = np.where(np.sum(w * nrm, 1, keepdims=True) < 0, -w, w).astype(np.float32)
    t, _, _, prim = q.closest(o, w)
    assert not np.any((t > 0) & (prim == -k - 1))  # never the sphere it leaves
    t_in, _, _, prim_in = q.closest(o, -w)
    cos = np.sum(w * nrm, 1)
    steep = cos > 0.05  # grazing rays from a float32 origin (off the surface by rounding) may miss
    assert np.all(t_in[steep] > 0)
    own = (prim_in == -k - 1) & steep
    assert own.sum() > 0.9 * steep.sum()  # mostly the own sphere's far side (others may be in between)
    expect = 2 * sph[k, 3] * cos
    pos_err = 8 * 2.0**-24 * (np.abs(sph[k, :3]).max(axis=1) + sph[k, 3]) / cos
    assert np.all(np.abs(t_in - expect)[own] <= (1e-5 * expect + pos_err)[own])
