"""Photon mapping (integrator ``photon``): the photon pass and the gather.

* Power is conserved: inside a closed diffuse sphere (albedo ρ) around a point light of
  power Φ = 4πI, the photons stored at first hits carry exactly Φ, and those stored at
  later hits carry Φ ρ / (1 − ρ) in expectation.
* The radiance estimate of a diffuse plane under a point light equals ρ E / π with the
  analytic irradiance E = I cos θ / d² (photons carrying direct light too).
* On a diffuse scene (the Cornell box) the photon image converges to the path-traced
  image: the error falls as photons grow, and as progressive passes are added.
* A pass's photons do not depend on how it is cut into photon tasks.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from service.scene import SceneError, validate_scene
from tests.scenes import camera, cornell_path, scene
from worker.render import SceneRenderer, render_frame


def sphere_around_point_light(rho=0.5, intensity=1.0, photons=100_000, **integ):
    return validate_scene(
        scene(
            [{"type": "sphere", "radius": 1.0, "flip_normals": True, "material": {"type": "diffuse", "reflectance": rho}}],
            lights=[{"type": "point", "position": [0, 0, 0], "intensity": intensity}],
            cam=camera((0, 0, 0), (0, 0, -1), fov=90.0),
        )
        | {"integrator": {"type": "photon", "photons": photons, "max_depth": 64, "rr_depth": 2, **integ}}
    )


def test_photon_power_is_conserved():
    rho, intensity, n = 0.5, 1.0, 100_000
    r = SceneRenderer(sphere_around_point_light(rho, intensity, n))
    with_direct = r.photon_tracer.trace(0, 0, n, store_direct=True)
    indirect = r.photon_tracer.trace(0, 0, n, store_direct=False)
    phi = 4 * math.pi * intensity
    direct_power = with_direct["power"].sum(axis=0, dtype=np.float64) - indirect["power"].sum(axis=0, dtype=np.float64)
    np.testing.assert_allclose(direct_power, phi, rtol=1e-4)
    # Roulette makes the indirect power a random sum: its standard error here is ~0.5 %.
    np.testing.assert_allclose(indirect["power"].sum(axis=0, dtype=np.float64), phi * rho / (1 - rho), rtol=0.02)
    np.testing.assert_allclose(np.linalg.norm(with_direct["pos"], axis=1), 1.0, atol=1e-4)


def test_radiance_estimate_of_a_plane_under_a_point_light():
    rho, intensity, h, W = 0.8, 2.0, 1.0, 24
    d = scene(
        [{"type": "rectangle", "material": {"type": "diffuse", "reflectance": rho}, "transform": [{"scale": 2.0}, {"rotate_x": -90}]}],
        lights=[{"type": "point", "position": [0.0, h, 0.0], "intensity": intensity}],
        cam=camera((0.0, 3.0, 0.0), (0.0, 0.0, 0.0), fov=30.0, up=(0.0, 0.0, -1.0)),
        width=W,
        height=W,
    )
    d["integrator"] = {
        "type": "photon",
        "spp": 16,
        "photons": 400_000,
        "nearest": 64,
        "max_depth": 1,
        "direct_lighting": "photons",
        "radius": 0.1,
    }
    sc = validate_scene(d)
    img, _ = render_frame(sc)
    right, up, back = sc.camera.basis()
    t = sc.camera.tan_half_fov()
    px = (np.arange(W) + 0.5) / W
    sx, sy = np.meshgrid(2 * px - 1, 1 - 2 * px)
    dirs = -back + sx[..., None] * t * right + sy[..., None] * t * up
    eye = np.array(sc.camera.eye)
    p = eye + (-eye[1] / dirs[..., 1])[..., None] * dirs
    to_light = np.array([0.0, h, 0.0]) - p
    dist = np.linalg.norm(to_light, axis=-1)
    expected = rho / math.pi * intensity * (to_light[..., 1] / dist) / dist**2
    rel = np.abs(img.rgba[..., 0] - expected) / expected
    # Measured: mean 0.0096, 95th percentile 0.022 (density-estimation blur and noise).
    assert rel.mean() < 0.02, rel.mean()
    assert np.quantile(rel, 0.95) < 0.05


@pytest.fixture(scope="module")
def cornell_path_traced():
    return render_cornell({"type": "path", "spp": 512, "seed": 7})


def render_cornell(integ):
    d = json.loads(cornell_path().read_text())
    d["film"].update(width=64, height=64, tile_size=32)
    d["integrator"] = integ
    img, _ = render_frame(validate_scene(d))
    return img.rgba[..., :3].astype(np.float64)


def block_error(img, ref, k=4):
    b = lambda a: a.reshape(64 // k, k, 64 // k, k, 3).mean(axis=(1, 3))
    return float((np.abs(b(img) - b(ref)) / (b(ref) + 0.05)).mean())


def test_photon_image_converges_to_the_path_traced_image(cornell_path_traced):
    ref = cornell_path_traced
    errors = []
    for photons in (12_500, 50_000, 200_000):
        img = render_cornell({"type": "photon", "spp": 8, "photons": photons, "photon_tasks": 2})
        errors.append(block_error(img, ref))
    # Measured: 0.033 / 0.019 / 0.012 (seed 0), 0.035 / 0.017 / 0.012 (seed 1).
    assert errors[0] > errors[1] > errors[2], errors
    assert errors[2] < 0.02, errors
    assert np.abs(img.mean(axis=(0, 1)) / ref.mean(axis=(0, 1)) - 1).max() < 0.015


def test_progressive_passes_converge(cornell_path_traced):
    ref = cornell_path_traced
    errors = [
        block_error(render_cornell({"type": "photon", "spp": 4, "photons": 12_500, "photon_tasks": 2, "passes": p, "radius": 0.08}), ref)
        for p in (1, 4, 16)
    ]
    # Measured: 0.029 / 0.018 / 0.0097.
    assert errors[0] > errors[1] > errors[2], errors
    assert errors[2] < 0.6 * errors[0], errors


def test_photon_tasks_do_not_change_the_photons():
    def photons(tasks):
        return SceneRenderer(sphere_around_point_light(photons=20_000, photon_tasks=tasks)).trace_pass(0)

    a, b = photons(1), photons(7)
    assert len(a) > 20_000
    for field in ("pos", "normal", "dir", "power"):
        np.testing.assert_array_equal(a[field], b[field])


def test_photon_settings_are_validated():
    base = json.loads(cornell_path().read_text())
    base["integrator"] = {"type": "photon", "photons": 10, "photon_tasks": 20}
    with pytest.raises(SceneError, match=r"integrator.photon_tasks: more tasks than photons"):
        validate_scene(base)
    base["integrator"] = {"type": "photon", "alpha": 1.5}
    with pytest.raises(SceneError, match=r"integrator.alpha: must be < 1"):
        validate_scene(base)
