"""The `disk` shape: exact intersection, Mitsuba's polar (u, v), and an emitting disk against closed forms.

* Rays against disks (plain, scaled unevenly and rotated, flipped, mirrored) on the device's per-ray
  traversal, against a numpy brute force in each disk's object space: the same rays hit (but those
  within 1e-4 of a rim), at the same t, reporting the disk's triangle A with barycentrics that
  rebuild the hit point, the disk's local (x, y) (the (u, v) the shading turns polar) and Mitsuba's
  normal (the transformed +z, turned by flip_normals).
* A checkerboard in (u, v) over an emitting disk seen face on: each pixel whose footprint lies in one check
  has the check's colour at (r, φ/2π) of its centre (the kernel's disk_uv), with the packet and the
  per-ray traversal alike.
* An emitting disk (radius R, radiance L) at height z over a diffuse floor: the floor's radiance is
  ρ/π · E, E = π L F with the view factor of a coaxial parallel disk at distance ρ off its axis,
  F = (1 − (z² + ρ² − R²) / sqrt((z² + ρ² + R²)² − 4 ρ² R²)) / 2 (on the axis R² / (R² + z²)),
  pixel by pixel, with next-event estimation (the disk's area sampling and pdf) and with BSDF
  sampling alone (its emission where rays hit it), and with bdpt on the axis; photons emitted from a
  disk light a floor through a ceiling as the path tracer does.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.scene import SceneError, validate_scene
from tests.scenes import camera, scene
from worker.geometry import GeometryBuffers, RayQueries
from worker.render import render_frame
from worker.scene_compile import compile_scene

DISKS = [
    {"type": "disk"},
    {"type": "disk", "radius": 0.7, "center": [0.2, -0.1, 0.3], "flip_normals": True,
     "transform": [{"scale": [1.5, 0.6, 1.0]}, {"rotate_x": 35}, {"rotate_y": -20}, {"translate": [3.0, 0.5, 0.0]}]},
    {"type": "disk", "radius": 1.2, "transform": [{"scale": [-1.0, 1.0, 1.0]}, {"rotate_y": 60}, {"translate": [-3.0, 0.0, 0.5]}]},
]  # fmt: skip


def _reference(shape, o, d):
    """(t, local xy, world normal) of each ray against the disk in its object space; t = inf where it misses."""
    m = shape.matrix() @ np.diag([shape.radius, shape.radius, 1.0, 1.0])
    m[:3, 3] += shape.matrix()[:3, :3] @ np.asarray(shape.center)
    inv = np.linalg.inv(m)
    oo = o @ inv[:3, :3].T + inv[:3, 3]
    dd = d @ inv[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -oo[:, 2] / dd[:, 2]
    xy = oo[:, :2] + t[:, None] * dd[:, :2]
    r = np.linalg.norm(xy, axis=1)
    t = np.where((t > 0) & (r <= 1.0), t, np.inf)
    n = np.linalg.inv(shape.matrix()[:3, :3]).T @ [0.0, 0.0, 1.0]
    n = n / np.linalg.norm(n) * (-1.0 if shape.flip_normals else 1.0)
    return t, xy, r, n


def test_rays_hit_disks_as_numpy_does(device):
    sc = validate_scene(scene(DISKS, lights=[{"type": "environment", "radiance": 1.0}]))
    cs = compile_scene(sc)
    assert len(cs.disks) == 3 and len(cs.triangles) == 6  # each disk: its bounding square's triangles, none in the tree
    q = RayQueries(device, GeometryBuffers.build(cs.triangles, cs.spheres, cs.parallelograms, disks=cs.disks))
    rng = np.random.default_rng(7)
    n = 6000
    o = rng.uniform(-6.0, 6.0, (n, 3))
    centres = np.array([s.world_axes()[0] for s in sc.shapes])
    aim = centres[rng.integers(0, 3, n)] + rng.uniform(-1.3, 1.3, (n, 3))  # hits, misses and near rims
    d = aim - o
    t, u, v, prim = q.closest(o, d)
    refs = [_reference(s, o, d) for s in sc.shapes]
    ts = np.stack([r[0] for r in refs])
    which = np.argmin(ts, axis=0)
    tref = ts[which, np.arange(n)]
    rim = np.stack([np.abs(r[2] - 1.0) < 1e-4 for r in refs]).any(axis=0)
    hit_ref, hit = np.isfinite(tref), prim != np.iinfo(np.int32).min
    assert hit_ref.sum() > 800 and (~hit_ref).sum() > 1500
    np.testing.assert_array_equal(hit[~rim], hit_ref[~rim])
    ok = hit & hit_ref & ~rim
    np.testing.assert_allclose(t[ok], tref[ok], rtol=2e-5)
    tri_a = np.asarray(cs.disks.triangles)[:, 0]
    np.testing.assert_array_equal(prim[ok], tri_a[which[ok]])
    # the barycentrics of triangle A rebuild the hit point, the local (x, y) (its (u, v)) and carry the normal
    A = cs.triangles[prim[ok]].astype(np.float64)
    b1, b2 = u[ok, None], v[ok, None]
    p = A[:, 0] + b1 * (A[:, 1] - A[:, 0]) + b2 * (A[:, 2] - A[:, 0])
    np.testing.assert_allclose(p, o[ok] + t[ok, None] * d[ok], atol=2e-4)
    uv = cs.tri_uvs[prim[ok]].astype(np.float64)
    xy = uv[:, 0] + b1 * (uv[:, 1] - uv[:, 0]) + b2 * (uv[:, 2] - uv[:, 0])
    xy_ref = np.stack([refs[k][1][i] for k, i in zip(which[ok], np.nonzero(ok)[0], strict=True)])
    np.testing.assert_allclose(xy, xy_ref, atol=2e-4)
    ng = cs.tri_ng[prim[ok], :3]
    np.testing.assert_allclose(ng, np.stack([refs[k][3] for k in which[ok]]), atol=1e-5)


def test_checkerboard_lies_at_the_polar_uv_of_mitsubas_disk():
    tex = {"type": "checkerboard", "color0": [0.9, 0.1, 0.1], "color1": [0.1, 0.1, 0.9], "checks": [4, 6]}
    # an emitter's texture: the pixels are the texture's colours exactly (no lighting, no noise)
    disk = {"type": "disk", "emission": [1.0, 1.0, 1.0], "emission_texture": tex, "transform": [{"rotate_z": 20}]}
    w = 32
    cam = {"type": "orthographic", "eye": [0, 0, 3], "target": [0, 0, 0], "up": [0, 1, 0], "film_width": 2.4}
    d = scene([disk], cam=cam, width=w, height=w, spp=4, max_depth=1, tile_size=w)
    from tests.test_lights_closed_form import render

    images = [render(d, packet_mode=mode)[..., :3] for mode in (True, False)]
    np.testing.assert_allclose(images[0], images[1], atol=1e-6)  # the packet and the per-ray traversal
    # each pixel's corners and centre, in the disk's local frame (turned by -20 degrees about z)
    s = np.array([0.02, 0.5, 0.98])
    px = (np.arange(w)[:, None] + s[None, :]) / w * 2.4 - 1.2  # (w, 3): x of the sub-positions, image right = +x
    x, y = px[None, :, None, :], -px[:, None, :, None]  # image down = -y
    c, sn = math.cos(math.radians(-20)), math.sin(math.radians(-20))
    lx, ly = c * x - sn * y, sn * x + c * y
    r = np.hypot(lx, ly)
    phi = np.mod(np.arctan2(ly, lx) / (2 * math.pi), 1.0)
    check = (np.floor(4 * r) + np.floor(6 * phi)).astype(int) % 2  # (w, w, 3, 3): colour1 where odd
    check = np.broadcast_to(check, (w, w, 3, 3))
    one = (check.min(axis=(2, 3)) == check.max(axis=(2, 3))) & (r.max(axis=(2, 3)) < 0.99)
    assert one.sum() > 200
    want = np.where(check[..., 1, 1, None] == 1, [0.1, 0.1, 0.9], [0.9, 0.1, 0.1])
    np.testing.assert_allclose(images[0][one], want[one], atol=2e-3)


R, Z, L, RHO = 0.5, 1.0, 4.0, 0.5


def view_factor(rho, r=R):
    """From a floor point rho off the axis, of a coaxial parallel disk of radius r at height Z."""
    return 0.5 * (1.0 - (Z**2 + rho**2 - r**2) / np.sqrt((Z**2 + rho**2 + r**2) ** 2 - 4.0 * rho**2 * r**2))


def lamp_scene(integrator="path", cam=None, spp=64, width=16, film=1.2):
    floor = {"type": "rectangle", "material": {"type": "diffuse", "reflectance": RHO}, "transform": [{"scale": 10.0}]}
    # facing down (flip_normals) at height Z: one-sided, its back black
    lamp = {
        "type": "disk", "radius": R, "center": [0.0, 0.0, Z], "flip_normals": True, "emission": [L, L, L],
        "material": {"type": "diffuse", "reflectance": 0.0},
    }  # fmt: skip
    cam = cam or {"type": "orthographic", "eye": [0, 0, 0.5], "target": [0, 0, 0], "up": [0, 1, 0], "film_width": film}
    d = scene([floor, lamp], cam=cam, width=width, height=width, spp=spp, max_depth=3, tile_size=width)
    if integrator != "path":
        d["integrator"] = {"type": integrator, "spp": spp, "max_depth": 3, "seed": 0}
    return d


@pytest.mark.parametrize("sampling", ["nee", "bsdf"])
def test_emitting_disk_lights_a_floor_as_the_view_factor_says(sampling):
    from tests.test_lights_closed_form import render

    w, film = 16, 1.2
    kw = {"prelude": "#define PATH_BSDF_ONLY 1"} if sampling == "bsdf" else {}
    img = render(lamp_scene(spp=64 if sampling == "nee" else 512, width=w, film=film), **kw)[..., :3]
    c = ((np.arange(w) + 0.5) / w * 2 - 1) * film / 2
    rho = np.hypot(c[None, :], c[:, None])
    want = RHO * L * view_factor(rho)  # rho/pi * pi L F
    assert abs(view_factor(0.0) - R**2 / (R**2 + Z**2)) < 1e-12
    got = img.mean(axis=2)
    np.testing.assert_allclose(got.mean(), want.mean(), rtol=0.01 if sampling == "nee" else 0.03)
    np.testing.assert_allclose(got, want, rtol=0.06 if sampling == "nee" else 0.2)


def test_bdpt_sees_the_disk_light():
    cam = camera((0.0, -0.6, 0.5), (0.0, 0.0, 0.0), fov=4.0, up=(0.0, 0.0, 1.0))
    image, _ = render_frame(validate_scene(lamp_scene("bdpt", cam=cam, spp=64, width=8)))
    np.testing.assert_allclose(image.rgba[..., :3].mean(), RHO * L * view_factor(0.0), rtol=0.05)


def test_photons_from_a_disk_light_agree_with_the_path_tracer():
    """The floor lit only by a ceiling that an upward disk lights: the photon map's light, emitted from the disk."""
    d = lamp_scene("path", cam=camera((1.6, 0.0, 0.2), (0.9, 0.0, 0.0), fov=6.0, up=(0.0, 0.0, 1.0)), spp=256, width=8)
    d["shapes"][1].update(center=[0.0, 0.0, 0.3], flip_normals=False)  # facing up
    ceiling = {"type": "rectangle", "flip_normals": True, "material": {"type": "diffuse", "reflectance": 0.8},
               "transform": [{"scale": 10.0}, {"translate": [0.0, 0.0, 1.0]}]}  # fmt: skip
    d["shapes"].append(ceiling)
    path, _ = render_frame(validate_scene(d))
    d["integrator"] = {"type": "photon", "spp": 16, "max_depth": 3, "seed": 0, "photons": 400000, "radius": 0.08}
    photon, _ = render_frame(validate_scene(d))
    want = path.rgba[..., :3].mean()
    assert want > 0.05
    np.testing.assert_allclose(photon.rgba[..., :3].mean(), want, rtol=0.08)


def test_disk_refusals_name_the_field():
    flat = {"type": "disk", "transform": [{"scale": [1.0, 0.0, 1.0]}]}
    with pytest.raises(Exception, match=r"shapes\.0.*transform|flattens"):
        validate_scene(scene([flat], lights=[{"type": "environment", "radiance": 1.0}]))
    cut = {"type": "disk", "material": {"type": "diffuse", "reflectance": 0.5, "opacity": {"type": "checkerboard"}}}
    with pytest.raises(SceneError, match=r"shapes\[0\]\.material: a disk's material takes no opacity"):
        validate_scene(scene([cut], lights=[{"type": "environment", "radiance": 1.0}]))


def test_a_disk_moving_while_the_shutter_is_open_is_accepted_an_emitting_one_too():
    """Moving disks blur (tests/test_motion_disks.py), emitting ones too (tests/test_motion_emitters.py), with the
    photon integrator too (one time per pass: tests/test_motion_photon.py)."""
    from tests.test_motion_blur import moving

    d = moving(4)
    d["shapes"][0] = {"type": "disk", "radius": 0.5}
    validate_scene(d)
    d["shapes"][0]["emission"] = [1.0, 1.0, 1.0]
    validate_scene(d)
    d["integrator"] = {"type": "photon"}
    validate_scene(d)
    d["camera"].pop("shutter")  # a still frame of the same animation: an emitter may move from frame to frame
    validate_scene(d)


def test_a_textured_disk_light_is_the_same_seen_and_sampled():
    """emission_texture on a disk: next-event estimation looks it up at the sampled point's polar (u, v)
    (light_emission_scale), BSDF sampling where its rays hit (surface_emission). Two checks along u = r:
    red within half the radius, blue outside, so the floor's red is the inner disk's view factor and its
    blue the ring's, pixel by pixel."""
    from tests.test_lights_closed_form import render

    red, blue = np.array([1.0, 0.2, 0.2]), np.array([0.2, 0.2, 1.0])
    tex = {"type": "checkerboard", "color0": red.tolist(), "color1": blue.tolist(), "checks": [2, 1]}
    w, film = 8, 1.6
    d = lamp_scene(spp=128, width=w, film=film)
    d["shapes"][1]["emission_texture"] = tex
    nee = render(d)[..., :3]
    d["integrator"]["spp"] = 1024
    bsdf = render(d, prelude="#define PATH_BSDF_ONLY 1")[..., :3]
    c = ((np.arange(w) + 0.5) / w * 2 - 1) * film / 2
    rho = np.hypot(c[None, :], c[:, None])[..., None]
    inner = view_factor(rho, R / 2)
    want = RHO * L * (red * inner + blue * (view_factor(rho) - inner))
    np.testing.assert_allclose(nee, want, rtol=0.06)
    np.testing.assert_allclose(bsdf.mean(axis=(0, 1)), want.mean(axis=(0, 1)), rtol=0.04)
