"""The microfacet materials whose models differ from Mitsuba's on purpose, against a numeric reference.

glTF's metallic-roughness model is not Mitsuba's principled BSDF; Mitsuba has no
F82-tint conductor; the rough plastic (Mitsuba's roughplastic, compared with
Mitsuba itself in tests/test_rough_coat.py) is here for the render pipeline's
part: the record, the coat table in the materials buffer, the kernel's lerp. So
these are rendered against a closed form instead: a ball under a
constant environment of radiance 1 and nothing else. Light leaving a convex
reflector never meets it again, so each pixel is the mean, over the pixel, of the
ball's directional albedo a(μo) = ∫ f(wo, wi) cos θi dωi at the viewing angle
(1 where the ray misses). a(μo) is integrated here in float64 from the BSDFs'
published formulas (written out below, independently of the kernels), over the
half vector on a Gauss-Legendre × uniform grid; the camera rays are the pinhole's
(kernels/camera/pinhole.cl), 8 × 8 per pixel (the box filter of one pixel
averages the pixel).

Also: the two_sided wrapper shades the back face as the front; without it the
back of a one-sided material is black.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import validate_scene
from tests.image_blocks import assert_blocks_agree, assert_means_agree, blocks
from worker.render import render_frame
from worker.rough_coat_transmittance import lerp_table, rough_coat

SIZE, FOV, EYE, RADIUS = 64, 40.0, np.array([0.0, 0.6, 3.4]), 1.0
SPP = 256

CASES = {
    "gltf_pbr": {"type": "gltf_pbr", "base_color": [0.9, 0.6, 0.3], "metallic": 0.4, "roughness": 0.5},
    "rough_plastic": {"type": "rough_plastic", "diffuse_reflectance": [0.7, 0.3, 0.1], "ior": 1.5, "alpha": 0.2},
    "rough_conductor_f82": {"type": "rough_conductor", "base_color": [0.95, 0.65, 0.3], "f82_tint": [0.9, 0.8, 0.7], "roughness": 0.5},
}


def ball_scene(material: dict, spp: int = SPP) -> dict:
    return {
        "camera": {"eye": EYE.tolist(), "target": [0.0, 0.0, 0.0], "up": [0.0, 1.0, 0.0], "fov": FOV},
        "film": {"width": SIZE, "height": SIZE, "tile_size": 32, "filter": {"type": "box", "radius": 0.5}},
        "integrator": {"type": "path", "spp": spp, "max_depth": 4, "seed": 1},
        "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": RADIUS, "material": material}],
        "lights": [{"type": "environment", "radiance": 1.0}],
    }


# -- the BSDFs in float64, from their specifications ---------------------------------
def fresnel_dielectric(c, eta):
    s2 = (1 - c**2) / eta**2
    ct = np.sqrt(np.clip(1 - s2, 0, None))
    rs, rp = (c - eta * ct) / (c + eta * ct), (eta * c - ct) / (eta * c + ct)
    return np.where(s2 >= 1, 1.0, 0.5 * (rs**2 + rp**2))


def schlick(f0, c):
    return f0 + (1 - f0) * (1 - c) ** 5


def ggx_D(cos_h, a):
    c2 = cos_h**2
    return a * a / (np.pi * (c2 * (a * a - 1) + 1) ** 2)


def smith_G1(cos_w, a):
    t2 = (1 - cos_w**2) / cos_w**2
    return 2 / (1 + np.sqrt(1 + a * a * t2))


def brdf_gltf(m, mu_o, wi_z, woh, h_z):
    """glTF 2.0 appendix B: (1 - F) c_diff / π + F D G1 G1 / (4 |N.L| |N.V|), per channel (last axis)."""
    base, metal, a = np.array(m["base_color"]), m["metallic"], m["roughness"] ** 2
    f0 = 0.04 * (1 - metal) + base * metal
    F = schlick(f0, woh[..., None])
    spec = ggx_D(h_z, a) * smith_G1(mu_o, a) * smith_G1(wi_z, a) / (4 * mu_o * wi_z)
    return (1 - F) * base * (1 - metal) / np.pi + F * spec[..., None]


def brdf_plastic(m, mu_o, wi_z, woh, h_z):
    """Mitsuba's roughplastic (nonlinear = false, GGX): F D G1 G1 / (4 cos cos) + ρ/(1 - R_int) t(μi) t(μo) / (π η²),
    t the rough coat's transmittance table interpolated linearly and R_int its internal reflectance
    (worker/rough_coat_transmittance.py, tested against an independent quadrature and Mitsuba in tests/test_rough_coat.py)."""
    rho, eta, a = np.array(m["diffuse_reflectance"]), m["ior"], m["alpha"]
    coat = rough_coat("ggx", a, eta)
    spec = fresnel_dielectric(woh, eta) * ggx_D(h_z, a) * smith_G1(mu_o, a) * smith_G1(wi_z, a) / (4 * mu_o * wi_z)
    diff = lerp_table(coat.table, wi_z) * lerp_table(coat.table, np.full_like(wi_z, mu_o)) / (np.pi * eta**2)
    return spec[..., None] + diff[..., None] * rho / (1 - coat.internal_reflectance)


def brdf_f82(m, mu_o, wi_z, woh, h_z):
    """Hoffman 2023: F = Schlick(F0, μ) - a μ (1 - μ)^6, a = Schlick(F0, 1/7)(1 - tint) / ((1/7)(6/7)^6)."""
    f0, tint, al = np.array(m["base_color"]), np.array(m["f82_tint"]), m["roughness"] ** 2
    mu = woh[..., None]
    a = schlick(f0, 1 / 7) * (1 - tint) / ((1 / 7) * (6 / 7) ** 6)
    F = schlick(f0, mu) - a * mu * (1 - mu) ** 6
    spec = ggx_D(h_z, al) * smith_G1(mu_o, al) * smith_G1(wi_z, al) / (4 * mu_o * wi_z)
    return F * spec[..., None]


BRDFS = {"gltf_pbr": brdf_gltf, "rough_plastic": brdf_plastic, "rough_conductor_f82": brdf_f82}


def directional_albedo(brdf, m, mu_o: float, n_theta=160, n_phi=96) -> np.ndarray:
    """∫ f cos θi dωi over the half vector h: wi = 2 (wo·h) h - wo, dωi = 4 (wo·h) dωh."""
    x, w = np.polynomial.legendre.leggauss(n_theta)
    th, wt = (x + 1) * np.pi / 4, w * np.pi / 4
    ph = (np.arange(n_phi) + 0.5) * 2 * np.pi / n_phi
    T, P = np.meshgrid(th, ph, indexing="ij")
    h = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1)
    wo = np.array([np.sqrt(1 - mu_o**2), 0.0, mu_o])
    woh = h @ wo
    wi_z = 2 * woh * h[..., 2] - mu_o
    ok = (woh > 0) & (wi_z > 1e-9)
    wi_zs, wohs = np.where(ok, wi_z, 1.0), np.where(ok, woh, 1.0)
    f = brdf(m, mu_o, wi_zs, wohs, h[..., 2])
    g = np.where(ok[..., None], f * wi_zs[..., None] * 4 * wohs[..., None], 0.0) * np.sin(T)[..., None]
    return np.einsum("ijc,i->c", g, wt) * (2 * np.pi / n_phi)


def reference_image(brdf, m) -> np.ndarray:
    mus = np.linspace(0.0, 1.0, 49)
    mus[0] = 1e-3
    table = np.array([directional_albedo(brdf, m, mu) for mu in mus])
    # the pinhole's rays through 8 x 8 points of each pixel
    fwd = -EYE / np.linalg.norm(EYE)
    right = np.cross(fwd, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    tan = np.tan(np.radians(FOV) / 2)
    k = 8
    s = (np.arange(SIZE * k) + 0.5) / k
    fy, fx = np.meshgrid(s, s, indexing="ij")
    d = fwd + (2 * fx / SIZE - 1)[..., None] * tan * right + (1 - 2 * fy / SIZE)[..., None] * tan * up
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    b = d @ EYE
    disc = b * b - (EYE @ EYE - RADIUS**2)
    hit = disc > 0
    t = -b - np.sqrt(np.where(hit, disc, 0.0))
    n = (EYE + t[..., None] * d) / RADIUS
    mu_o = np.clip(-(n * d).sum(-1), 0.0, 1.0)
    px = np.stack([np.interp(mu_o, mus, table[:, c]) for c in range(3)], -1)
    px = np.where(hit[..., None], px, 1.0)
    return px.reshape(SIZE, k, SIZE, k, 3).mean(axis=(1, 3))


@pytest.fixture(scope="module", params=sorted(CASES))
def ours_and_reference(request):
    name = request.param
    image, _ = render_frame(validate_scene(ball_scene(CASES[name])))
    return name, image.rgba[..., :3].astype(np.float64), reference_image(BRDFS[name], CASES[name])


def test_channel_means_agree(ours_and_reference):
    name, ours, ref = ours_and_reference
    assert_means_agree(name, ours, ref)


def test_block_errors_are_noise_sized(ours_and_reference):
    name, ours, ref = ours_and_reference
    # the bounds are 0.005 / 0.04; ours reach 0.0002 / 0.0007 at 256 spp
    assert_blocks_agree(name, ours, ref, 0.002, 0.01)


def test_the_ball_is_not_the_background(ours_and_reference):
    """The reference is not trivially 1: the ball is darker than the sky it reflects (energy is lost)."""
    name, ours, ref = ours_and_reference
    assert ref[SIZE // 2, SIZE // 2].max() < 0.98 and ours[SIZE // 2, SIZE // 2].max() < 0.98, name


def _pane(material: dict, flip: bool) -> dict:
    # a square facing the camera (+z), or turned away (its back to the camera)
    rot = [{"rotate_y": 180.0}] if flip else []
    return {
        "camera": {"eye": [0.0, 0.0, 3.0], "target": [0.0, 0.0, 0.0], "up": [0.0, 1.0, 0.0], "fov": 30.0},
        "film": {"width": 16, "height": 16, "filter": {"type": "box", "radius": 0.5}},
        "integrator": {"type": "path", "spp": 256, "max_depth": 3},
        "shapes": [{"type": "rectangle", "material": material, "transform": rot}],
        "lights": [{"type": "environment", "radiance": 1.0}, {"type": "point", "position": [0.5, 1.0, 2.0], "intensity": 3.0}],
    }


@pytest.mark.parametrize("inner", [CASES["gltf_pbr"], {"type": "rough_conductor", "material": "Cu", "alpha": 0.3}], ids=["gltf", "cu"])
def test_two_sided_shades_the_back_as_the_front(inner):
    def centre(d):
        image, _ = render_frame(validate_scene(d))
        return image.rgba[4:12, 4:12, :3].astype(np.float64).mean(axis=(0, 1))

    front = centre(_pane(inner, flip=False))
    back_one_sided = centre(_pane(inner, flip=True))
    back_two_sided = centre(_pane({"type": "two_sided", "bsdf": inner}, flip=True))
    assert front.min() > 0.05
    np.testing.assert_array_equal(back_one_sided, 0.0)
    np.testing.assert_allclose(back_two_sided, front, rtol=0.02)
