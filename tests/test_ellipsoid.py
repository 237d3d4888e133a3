"""Ellipsoids: spheres under a non-uniform transform (kernels/geometry/ellipsoid_intersector.cl).

* Through the BVH (sphere tree, exact boxes), mixed with uniform spheres: the
  closest hit's t, primitive and normal, and the any-hit answer, against a
  float64 reference (the ray mapped by A^-1, the unit-sphere quadratic, the
  normal A^-T u) over random rays and random affine maps with rotations and shears.
* The box of an ellipsoid is exact: the support of c + A·(unit sphere) along each axis.
* A render of an ellipsoid equals the render of a finely tessellated mesh of the
  same ellipsoid (exact vertex normals) within the tessellation's and the noise's error,
  through the path tracer's packet traversal.
* The contract takes a non-uniform sphere; an emitting one is refused, naming the field.
"""

from __future__ import annotations

import numpy as np
import pytest
from geometry_kernels import device, random_unit

from service.scene import SceneError, validate_scene
from tests.image_blocks import blocks
from worker.bvh.ellipsoids import Ellipsoids
from worker.geometry import GeometryBuffers, RayQueries
from worker.render import render_frame


@pytest.fixture(scope="module")
def dev():
    return device()


def random_maps(rng, k):
    """k random x = c + A u: a rotation, per-axis scales 0.2..1.5, a shear, a random centre."""
    q, _ = np.linalg.qr(rng.normal(size=(k, 3, 3)))
    scale = rng.uniform(0.2, 1.5, (k, 3))
    shear = np.eye(3) + np.triu(rng.uniform(-0.4, 0.4, (k, 3, 3)), 1)
    a = q @ (shear * scale[:, None, :])
    return rng.uniform(-6, 6, (k, 3)), a


def oct_decode(u, v):
    z = 1 - np.abs(u) - np.abs(v)
    x = np.where(z >= 0, u, (1 - np.abs(v)) * np.sign(u + (u == 0)))
    y = np.where(z >= 0, v, (1 - np.abs(u)) * np.sign(v + (v == 0)))
    n = np.stack([x, y, z], -1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def reference(o, d, centres, maps):
    """float64 closest hit over every ellipsoid: (t, index or -1, world normal)."""
    o, d = o.astype(np.float64), d.astype(np.float64)
    inv = np.linalg.inv(maps)
    f = np.einsum("kij,rkj->rki", inv, o[:, None] - centres[None])
    g = np.einsum("kij,rj->rki", inv, d)
    a, b, c = (g * g).sum(-1), (f * g).sum(-1), (f * f).sum(-1) - 1
    disc = b * b - a * c
    sq = np.sqrt(np.maximum(disc, 0))
    t0, t1 = (-b - sq) / a, (-b + sq) / a
    t = np.where(t0 > 1e-9, t0, np.where(t1 > 1e-9, t1, np.inf))
    t = np.where(disc >= 0, t, np.inf)
    k = np.argmin(t, 1)
    best = t[np.arange(len(o)), k]
    u = f[np.arange(len(o)), k] + best[:, None] * g[np.arange(len(o)), k]
    n = np.einsum("rji,rj->ri", inv[k], np.where(np.isfinite(best)[:, None], u, 0))
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return best, np.where(np.isfinite(best), k, -1), n, t


def test_exact_boxes():
    rng = np.random.default_rng(2)
    c, a = random_maps(rng, 50)
    lo, hi = Ellipsoids(np.arange(50), c, a).boxes()
    # the support point along +-e_i is u = +-A^T e_i / |A^T e_i|: it lies on the box's faces
    for i in range(3):
        u = a[:, i, :] / np.linalg.norm(a[:, i, :], axis=1, keepdims=True)
        top, bottom = c + np.einsum("kij,kj->ki", a, u), c - np.einsum("kij,kj->ki", a, u)
        assert np.all(top[:, i] <= hi[:, i]) and np.all(hi[:, i] - top[:, i] < 1e-5 * (1 + np.abs(top[:, i])))
        assert np.all(bottom[:, i] >= lo[:, i]) and np.all(bottom[:, i] - lo[:, i] < 1e-5 * (1 + np.abs(bottom[:, i])))
    p = c[:, None] + np.einsum("kij,nj->kni", a, random_unit(rng, 2000))  # and every point is inside
    assert np.all(p >= lo[:, None]) and np.all(p <= hi[:, None])


def test_hits_match_float64_through_the_bvh(dev):
    rng = np.random.default_rng(7)
    k, m = 60, 20
    c, a = random_maps(rng, k)
    # uniform spheres in the same tree (their own fast path), placed away from the ellipsoids
    sph_c = rng.uniform(-6, 6, (m, 3)) + [0, 0, 20]
    sph_r = rng.uniform(0.3, 1.0, m)
    spheres = np.concatenate(
        [np.concatenate([c, np.sqrt((a**2).sum(2)).max(1, keepdims=True)], 1), np.concatenate([sph_c, sph_r[:, None]], 1)]
    ).astype(np.float32)
    ell = Ellipsoids(np.arange(k), c, a)
    q = RayQueries(dev, GeometryBuffers.build(np.zeros((0, 3, 3), np.float32), spheres, ellipsoids=ell))
    n = 20000
    o = (rng.uniform(-10, 10, (n, 3)) + random_unit(rng, n) * 12).astype(np.float32)
    target = c[rng.integers(0, k, n)] + rng.normal(size=(n, 3)) * 0.8
    d = (target - o).astype(np.float32)
    d *= rng.uniform(0.3, 3.0, (n, 1)).astype(np.float32)  # t is in units of |d|: any length
    t, u, v, prim = q.closest(o, d)
    t_ref, k_ref, n_ref, all_t = reference(o, d, c, a)
    # the uniform spheres are far (z + 20) and behind none of these targets; reference them too
    fs = o[:, None].astype(np.float64) - sph_c[None]
    dd = d.astype(np.float64)
    ba, bb, bc = (dd * dd).sum(1)[:, None], (fs * dd[:, None]).sum(-1), (fs * fs).sum(-1) - sph_r**2
    disc = bb * bb - ba * bc
    s0, s1 = (-bb - np.sqrt(np.maximum(disc, 0))) / ba, (-bb + np.sqrt(np.maximum(disc, 0))) / ba
    ts = np.where(disc >= 0, np.where(s0 > 0, s0, np.where(s1 > 0, s1, np.inf)), np.inf).min(1)  # origins may be inside
    hit_ref = np.isfinite(t_ref) & (t_ref < ts)
    # away from grazing rays and near-ties between two ellipsoids
    second = np.sort(all_t, 1)[:, 1]
    clear = hit_ref & (second > t_ref * (1 + 1e-3))
    cos = np.abs((n_ref * dd).sum(1)) / np.linalg.norm(dd, axis=1)
    clear &= cos > 0.02
    assert clear.sum() > 0.4 * n, clear.sum()
    assert np.all(prim[clear] == -k_ref[clear] - 1)
    rel = np.abs(t[clear] - t_ref[clear]) / t_ref[clear]
    assert np.all(rel < 2e-5 + 2e-6 / cos[clear]), rel.max()
    n_dev = oct_decode(u[clear].astype(np.float64), v[clear].astype(np.float64))
    assert np.all((n_dev * n_ref[clear]).sum(1) > 1 - 1e-6), np.min((n_dev * n_ref[clear]).sum(1))
    # misses are misses (clear of the silhouette)
    far = ~np.isfinite(t_ref) & ~np.isfinite(ts)
    assert far.sum() > 0.05 * n
    assert not np.any((t > 0) & far)
    occ = q.occluded(o, d, tmax=np.where(clear, t_ref * 0.999, 3e38))
    assert not np.any(occ[clear])  # nothing before the first hit
    assert np.all(q.occluded(o, d)[clear])


def test_rays_leaving_the_surface_do_not_hit_it(dev):
    rng = np.random.default_rng(9)
    c, a = random_maps(rng, 1)
    ell = Ellipsoids(np.arange(1), c, a)
    sph = np.concatenate([c, [[np.sqrt((a**2).sum(2)).max()]]], 1).astype(np.float32)
    q = RayQueries(dev, GeometryBuffers.build(np.zeros((0, 3, 3), np.float32), sph, ellipsoids=ell))
    n = 5000
    uo = random_unit(rng, n)
    p = c[0] + uo @ a[0].T
    nrm = uo @ np.linalg.inv(a[0])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    w = random_unit(rng, n)
    w = np.where((w * nrm).sum(1, keepdims=True) < 0, -w, w)
    steep = (w * nrm).sum(1) > 0.05
    t, _, _, _ = q.closest(p.astype(np.float32), w.astype(np.float32))
    assert not np.any(t[steep] > 0)  # outward: never its own surface again
    t_in, _, _, prim_in = q.closest(p.astype(np.float32), (-w).astype(np.float32))
    assert np.mean((t_in > 1e-3) & (prim_in == -1))[()] > 0.99 * steep.mean() - 0.01  # inward: the far side


def ellipsoid_scene(shape: dict, size=40, spp=64) -> dict:
    return {
        "camera": {"eye": [0.0, 0.8, 4.0], "target": [0.0, 0.0, 0.0], "up": [0.0, 1.0, 0.0], "fov": 40.0},
        "film": {"width": size, "height": size, "tile_size": 16, "filter": {"type": "box", "radius": 0.5}},
        "integrator": {"type": "path", "spp": spp, "max_depth": 3, "seed": 3},
        "shapes": [shape],
        "lights": [{"type": "environment", "radiance": 0.3}, {"type": "point", "position": [2.0, 3.0, 3.0], "intensity": 12.0}],
    }


TRANSFORM = [{"scale": [1.3, 0.6, 0.8]}, {"rotate_z": 25.0}, {"rotate_y": 30.0}, {"translate": [0.1, 0.0, 0.0]}]


def tessellated(matrix: np.ndarray, n_theta=96, n_phi=192) -> dict:
    """A UV-sphere mesh of the ellipsoid c + A u with its exact normals A^-T u (world space)."""
    th = np.linspace(0, np.pi, n_theta + 1)
    ph = np.linspace(0, 2 * np.pi, n_phi + 1)[:-1]
    T, P = np.meshgrid(th, ph, indexing="ij")
    u = np.stack([np.sin(T) * np.cos(P), np.cos(T), np.sin(T) * np.sin(P)], -1).reshape(-1, 3)
    a, c = matrix[:3, :3], matrix[:3, 3]
    verts = u @ a.T + c
    nrm = u @ np.linalg.inv(a)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    i = np.arange(n_theta)[:, None] * n_phi
    j = np.arange(n_phi)[None]
    p00, p01 = i + j, i + (j + 1) % n_phi
    p10, p11 = p00 + n_phi, p01 + n_phi
    tris = np.concatenate([np.stack([p00, p01, p11], -1).reshape(-1, 3), np.stack([p00, p11, p10], -1).reshape(-1, 3)])
    # wind counter-clockwise about the outward normal
    e = np.cross(verts[tris[:, 1]] - verts[tris[:, 0]], verts[tris[:, 2]] - verts[tris[:, 0]])
    out = (e * (verts[tris].mean(1) - c)).sum(1) < 0
    tris[out] = tris[out][:, [0, 2, 1]]
    keep = np.linalg.norm(e, axis=1) > 0  # the poles' degenerate triangles
    return {"type": "mesh", "vertices": verts.tolist(), "indices": tris[keep].tolist(), "normals": nrm.tolist()}


def test_render_equals_a_fine_mesh():
    material = {"type": "diffuse", "reflectance": [0.7, 0.5, 0.3]}
    shape = {"type": "sphere", "radius": 1.0, "transform": TRANSFORM, "material": material}
    scene = validate_scene(ellipsoid_scene(shape))
    assert scene.shapes[0].is_ellipsoid()
    ours, _ = render_frame(scene)
    mesh = tessellated(scene.shapes[0].matrix())
    mesh["material"] = material
    ref, _ = render_frame(validate_scene(ellipsoid_scene(mesh)))
    a, b = ours.rgba.astype(np.float64), ref.rgba.astype(np.float64)
    # coverage: the same silhouette (the mesh's chords sit inside by < 1e-4 of the size)
    assert np.abs(a[..., 3] - b[..., 3]).mean() < 2e-3
    ba, bb = blocks(a[..., :3], 8), blocks(b[..., :3], 8)
    rel = np.abs(ba - bb) / (bb + 0.05)
    assert rel.mean() < 0.01 and rel.max() < 0.05, (rel.mean(), rel.max())
    # and it is not the bounding sphere or the unscaled sphere
    round_ball, _ = render_frame(validate_scene(ellipsoid_scene({"type": "sphere", "radius": 1.0, "material": material})))
    assert np.abs(round_ball.rgba[..., 3] - a[..., 3]).mean() > 0.05


def test_contract():
    d = ellipsoid_scene({"type": "sphere", "transform": [{"scale": [1, 2, 1]}]})
    assert validate_scene(d).shapes[0].is_ellipsoid()
    d["shapes"][0]["emission"] = [1, 1, 1]
    with pytest.raises(SceneError) as e:
        validate_scene(d)
    assert any(m.startswith("shapes[0].emission: an ellipsoid") for m in e.value.messages), e.value.messages
    flat = ellipsoid_scene({"type": "sphere", "transform": [{"matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]]}]})
    with pytest.raises(SceneError) as e:
        validate_scene(flat)
    assert any("shapes[0].transform" in m for m in e.value.messages), e.value.messages
