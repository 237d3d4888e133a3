"""Scenes whose radiance is known in closed form (pbrt-v4's integrators_test style).

* Inside a closed sphere of diffuse albedo ρ = 0.5 that emits Le = 0.5 the radiance is
  Le / (1 − ρ) = 1 everywhere.
* The same sphere, not emitting, around a point light of intensity I at its centre:
  L = (ρ/π)(I/r²)/(1 − ρ); I = π, r = 1 gives 1.
* White furnace: under a constant environment L_env, an albedo-1 diffuse sphere, a
  perfect mirror and a clear dielectric all return L_env.
* A diffuse plane under a spherical emitter of radius R and radiance Le: the irradiance
  at a point that sees the whole sphere is E = π Le (R/d)² cos θ, so L = ρ E / π (direct).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.scene import validate_scene
from tests.scenes import camera, scene
from worker.render import render_frame


def render(d):
    image, _ = render_frame(validate_scene(d))
    return image


def inside_sphere_scene(**kw):
    return scene(
        [
            {
                "type": "sphere",
                "radius": 1.0,
                "flip_normals": True,
                "material": {"type": "diffuse", "reflectance": 0.5},
                **kw.pop("sphere", {}),
            }
        ],
        cam=camera((0, 0, 0), (0, 0, -1), fov=90.0),
        max_depth=200,
        rr_depth=3,
        **kw,
    )


def assert_uniformly_one(rgb):
    # Seeds 0-3 at 128 spp: |mean - 1| <= 0.003, 95th percentile of |L - 1| <= 0.074, max <= 0.141.
    err = np.abs(rgb - 1.0)
    assert rgb.mean() == pytest.approx(1.0, rel=0.01)
    assert np.quantile(err, 0.95) < 0.1
    assert err.max() < 0.2


def test_closed_emitting_sphere_is_one_everywhere():
    img = render(inside_sphere_scene(sphere={"emission": 0.5}, spp=128))
    assert_uniformly_one(img.rgba[..., :3])
    np.testing.assert_allclose(img.rgba[..., 3], 1.0)


def test_point_light_in_closed_sphere():
    img = render(inside_sphere_scene(lights=[{"type": "point", "position": [0, 0, 0], "intensity": math.pi}], spp=128))
    assert_uniformly_one(img.rgba[..., :3])


FURNACE = [
    ("diffuse", {"type": "diffuse", "reflectance": 1.0}, 0.01),
    ("mirror", {"type": "mirror", "reflectance": 1.0}, 1e-4),
    ("dielectric", {"type": "dielectric", "ior": 1.5}, 2e-3),
]


@pytest.mark.parametrize("name,material,tol", FURNACE, ids=[f[0] for f in FURNACE])
def test_white_furnace(name, material, tol):
    L_env = 0.6
    img = render(
        scene(
            [{"type": "sphere", "radius": 0.8, "material": material}],
            lights=[{"type": "environment", "radiance": L_env}],
            cam=camera((0, 0, 3), (0, 0, 0), fov=40.0),
            spp=32,
            max_depth=64,
            rr_depth=64,
        )
    )
    rgb = img.rgba[..., :3]
    covered = img.rgba[..., 3] > 0.999
    assert covered.sum() > 50, "the sphere should fill the middle of the frame"
    assert rgb[covered].mean() == pytest.approx(L_env, rel=tol)
    assert rgb[~covered & (img.rgba[..., 3] < 1e-6)] == pytest.approx(L_env, rel=1e-6)


def test_sphere_light_irradiance_on_a_plane():
    rho, Le, R, h = 0.7, 4.0, 0.25, 1.0
    W = 24
    # A 2x2 diffuse floor at y = 0 seen from straight above; the emitter hangs at height h.
    d = scene(
        [
            {"type": "rectangle", "material": {"type": "diffuse", "reflectance": rho}, "transform": [{"rotate_x": -90}]},
            {"type": "sphere", "center": [0.0, h, 0.0], "radius": R, "emission": Le, "material": {"type": "diffuse", "reflectance": 0.0}},
        ],
        cam=camera((0.0, 3.0, 0.0), (0.0, 0.0, 0.0), fov=30.0, up=(0.0, 0.0, -1.0)),
        width=W,
        height=W,
        spp=64,
        max_depth=2,
    )
    sc = validate_scene(d)
    img = render(d)
    # Pixel centres → floor points, by the same pinhole mapping.
    right, up, back = sc.camera.basis()
    t = sc.camera.tan_half_fov()
    px = (np.arange(W) + 0.5) / W
    sx, sy = np.meshgrid(2 * px - 1, 1 - 2 * px)
    dirs = -back[None, None] + sx[..., None] * t * right + sy[..., None] * t * up
    eye = np.array(sc.camera.eye)
    tt = -eye[1] / dirs[..., 1]
    p = eye + tt[..., None] * dirs
    to_c = np.array([0.0, h, 0.0]) - p
    dist = np.linalg.norm(to_c, axis=-1)
    cos_t = to_c[..., 1] / dist
    expected = rho / math.pi * math.pi * Le * (R / dist) ** 2 * cos_t
    # Leave out pixels whose footprint may touch the emitter itself (ray within 1.5 R of its centre).
    c = np.array([0.0, h, 0.0])
    u = dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)
    miss = np.linalg.norm(np.cross(c - eye, u), axis=-1) > 1.5 * R
    floor = miss
    got = img.rgba[..., 0]
    rel = np.abs(got[floor] - expected[floor]) / expected[floor]
    assert rel.mean() < 0.01, rel.mean()
    assert np.quantile(rel, 0.99) < 0.05
