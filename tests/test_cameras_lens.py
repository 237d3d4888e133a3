"""The thin-lens and orthographic cameras (kernels/camera/), the concentric disk and the fov axes.

- thin lens: every ray of one film position, whatever its lens sample, passes
  through that film position's point on the plane of focus (a point there stays
  sharp), and that point is where the pinhole ray of the film position meets the
  plane; the rays start on the lens disk;
- the blur of an out-of-focus point: the bundle of one film position, seen from
  the lens centre at depth z, spreads over a film circle whose diameter is the
  thin-lens circle of confusion 2 A |z − z_f| / (z z_f) (angular; in pixels
  through the film's scale), measured from the rays' spread;
- concentric disk: chi-square of its points in (r², φ), where the uniform disk
  is uniform, and inside the unit disk;
- orthographic: all rays parallel to forward, starting on the film rectangle
  where its film position says; a point in front lands at the film position its
  projection gives;
- the fov axis conversion (x, y, diagonal, smaller, larger).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import kernels
from tests.chi2 import N_TESTS, PlanarDomain, chi2_test, corrected_alpha
from worker.camera_fov import tan_half_fov_y

ALPHA = corrected_alpha(n_tests=N_TESTS + 40)

KERNEL = r"""
#include "camera/thin_lens.cl"
#include "camera/orthographic.cl"
#include "sampling/sobol_owen.cl"

// Ray i: film position film[i] (or film[0] when n_film == 1), lens sample i of the sampler.
__kernel void thin_lens_k(float4 o, float4 r, float4 u, float4 f, int w, int h, float aperture, float focus,
                          uint seed, int n, int n_film, __global const float2* film,
                          __global float4* out_o, __global float4* out_d) {
    int i = get_global_id(0);
    if (i >= n) return;
    ThinLensCamera c = thin_lens_make(o, r, u, f, w, h, aperture, focus);
    Sampler s = sampler_start(seed, (uint)i, 0u, 1u);
    float2 ul = sampler_next_2d(&s);
    float3 org;
    float3 d = thin_lens_ray(&c, film[n_film == 1 ? 0 : i], ul, &org);
    out_o[i] = (float4)(org, 0.0f);
    out_d[i] = (float4)(d, 0.0f);
}

__kernel void ortho_k(float4 o, float4 r, float4 u, float4 f, int w, int h, float fw, float fh, int n,
                      __global const float2* film, __global float4* out_o, __global float4* out_d) {
    int i = get_global_id(0);
    if (i >= n) return;
    OrthoCamera c = orthographic_make(o, r, u, f, w, h, fw, fh);
    float3 org;
    float3 d = orthographic_ray(&c, film[i], &org);
    out_o[i] = (float4)(org, 0.0f);
    out_d[i] = (float4)(d, 0.0f);
}

__kernel void disk_k(uint seed, int n, __global float2* out) {
    int i = get_global_id(0);
    if (i >= n) return;
    Sampler s = sampler_start(seed, (uint)i, 0u, 1u);
    out[i] = square_to_disk_concentric(sampler_next_2d(&s));
}
"""

W, H = 64, 48
FOV_Y = 40.0
EYE = np.array([0.5, 1.0, 4.0])
TARGET = np.array([0.2, 0.8, 0.0])


def frame():
    fwd = TARGET - EYE
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    return right, up, fwd


def f4(v):
    return np.array([*v, 0.0], np.float32)


class Cams:
    def __init__(self, device):
        import pyopencl as cl

        self.device = device
        prog = device.program(kernels.source_from_text(KERNEL))
        self.thin = cl.Kernel(prog, "thin_lens_k")
        self.ortho = cl.Kernel(prog, "ortho_k")
        self.disk = cl.Kernel(prog, "disk_k")

    def _launch(self, kernel, n, args, n_out, kind):
        import pyopencl as cl
        import pyopencl.array as cla

        outs = [cla.empty(self.device.queue, n, kind) for _ in range(n_out)]
        kernel(self.device.queue, (self.device.global_size(n),), (self.device.local_size,), *args, *[x.data for x in outs])
        return [x.get() for x in outs]

    def _film(self, film):
        import pyopencl as cl
        import pyopencl.array as cla

        return cla.to_device(self.device.queue, np.ascontiguousarray(film, np.float32).view(cl.cltypes.float2).ravel()).data

    @staticmethod
    def _xyz(a):
        return np.stack([a["x"], a["y"], a["z"]], -1).astype(np.float64)

    def thin_lens(self, film, aperture, focus, n, seed=3):
        import pyopencl as cl

        right, up, fwd = frame()
        t = math.tan(math.radians(FOV_Y) / 2)
        args = [f4(EYE), f4(right * t * W / H), f4(up * t), f4(fwd), np.int32(W), np.int32(H), np.float32(aperture), np.float32(focus)]
        args += [np.uint32(seed), np.int32(n), np.int32(len(film)), self._film(film)]
        o, d = self._launch(self.thin, n, args, 2, cl.cltypes.float4)
        return self._xyz(o), self._xyz(d)

    def orthographic(self, film, fw, fh):
        import pyopencl as cl

        right, up, fwd = frame()
        args = [f4(EYE), f4(right * 3.0), f4(up * 0.5), f4(fwd * 2.0), np.int32(W), np.int32(H), np.float32(fw), np.float32(fh)]
        args += [np.int32(len(film)), self._film(film)]
        o, d = self._launch(self.ortho, len(film), args, 2, cl.cltypes.float4)
        return self._xyz(o), self._xyz(d)

    def disk_points(self, n, seed=5):
        import pyopencl as cl

        (p,) = self._launch(self.disk, n, [np.uint32(seed), np.int32(n)], 1, cl.cltypes.float2)
        return np.stack([p["x"], p["y"]], -1).astype(np.float64)


@pytest.fixture(scope="module")
def cams(device):
    return Cams(device)


def pinhole_dir(film):
    """The pinhole ray direction of a film position (pinhole.cl's mapping, float64)."""
    right, up, fwd = frame()
    t = math.tan(math.radians(FOV_Y) / 2)
    sx, sy = 2 * film[0] / W - 1, 1 - 2 * film[1] / H
    d = fwd + sx * t * W / H * right + sy * t * up
    return d / np.linalg.norm(d)


@pytest.mark.parametrize("film", [(32.0, 24.0), (5.5, 40.25), (60.0, 3.0)])
def test_thin_lens_point_on_focal_plane_is_sharp(cams, film):
    aperture, focus, n = 0.25, 3.0, 20000
    o, d = cams.thin_lens(np.array([film]), aperture, focus, n)
    right, up, fwd = frame()
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-5)
    # the rays start on the lens disk (in the plane through the eye, perpendicular to forward), and fill it
    rel = o - EYE
    np.testing.assert_allclose(rel @ fwd, 0.0, atol=1e-6)
    r = np.linalg.norm(rel, axis=1)
    assert r.max() <= aperture * (1 + 1e-5) and r.max() > 0.99 * aperture
    # each ray meets the plane of focus at the same point: where the pinhole ray of `film` meets it
    t = (focus - rel @ fwd) / (d @ fwd)
    hits = o + t[:, None] * d
    dp = pinhole_dir(film)
    expected = EYE + dp * (focus / (dp @ fwd))
    np.testing.assert_allclose(hits, np.broadcast_to(expected, hits.shape), atol=2e-5 * focus)


@pytest.mark.parametrize("depth", [1.5, 2.2, 6.0, 20.0])
def test_thin_lens_blur_circle_matches_the_thin_lens_formula(cams, depth):
    aperture, focus, n = 0.2, 3.0, 200_000
    centre = (W / 2, H / 2)
    o, d = cams.thin_lens(np.array([centre]), aperture, focus, n)
    right, up, fwd = frame()
    # the bundle at depth z, seen from the lens centre: film offsets in pixels
    t = (depth - (o - EYE) @ fwd) / (d @ fwd)
    x = o + t[:, None] * d - EYE
    tan_y = math.tan(math.radians(FOV_Y) / 2)
    px_per_unit = (H / 2) / tan_y  # film pixels per unit of tan(angle) from the axis
    film_xy = np.stack([(x @ right) / (x @ fwd), (x @ up) / (x @ fwd)], -1) * px_per_unit
    rad = np.linalg.norm(film_xy, axis=1)  # the film centre's pinhole ray is the axis: the circle is centred on 0
    # a uniform disk of radius R has E[r²] = R²/2; and no ray falls outside it
    measured = 2 * math.sqrt(2 * np.mean(rad**2))
    coc = 2 * aperture * abs(depth - focus) / (depth * focus) * px_per_unit  # thin-lens circle of confusion, pixels
    assert abs(measured / coc - 1) < 5e-3, f"blur circle {measured:.4f} px, thin-lens formula {coc:.4f} px"
    assert rad.max() <= 0.5 * coc * (1 + 1e-4) and rad.max() > 0.5 * coc * 0.99


def test_zero_aperture_is_the_pinhole(cams):
    film = np.array([[10.25, 7.5], [63.0, 47.0], [0.0, 0.0]])
    for f in film:
        o, d = cams.thin_lens(np.array([f]), 0.0, 2.0, 64)
        np.testing.assert_allclose(o, np.broadcast_to(EYE, o.shape), atol=1e-6)
        np.testing.assert_allclose(d, np.broadcast_to(pinhole_dir(f), d.shape), atol=2e-6)


def test_concentric_disk_uniform_chi2(cams):
    n = 1_000_000
    p = cams.disk_points(n)
    r2 = np.sum(p**2, axis=1)
    assert r2.max() <= 1.0 + 1e-6
    phi = np.mod(np.arctan2(p[:, 1], p[:, 0]), 2 * np.pi)
    domain = PlanarDomain(lo=(0.0, 0.0), hi=(1.0, 2 * np.pi), res=(40, 40))
    observed = domain.histogram(np.stack([np.minimum(r2, 1 - 1e-12), phi], -1))
    expected = np.full(observed.shape, n / observed.size)  # uniform on the disk = uniform in (r², φ)
    result = chi2_test(observed, expected)
    assert result.p_value > ALPHA, f"concentric disk: {result}"


def test_orthographic_rays(cams):
    rng = np.random.default_rng(2)
    film = np.concatenate([rng.random((500, 2)) * [W, H], [[0, 0], [W, H], [W / 2, H / 2]]])
    fw, fh = 4.0, 3.0
    o, d = cams.orthographic(film, fw, fh)
    right, up, fwd = frame()
    np.testing.assert_allclose(d, np.broadcast_to(fwd, d.shape), atol=1e-6)  # parallel, along forward
    sx, sy = 2 * film[:, 0] / W - 1, 1 - 2 * film[:, 1] / H
    expected = EYE + (sx * fw / 2)[:, None] * right + (sy * fh / 2)[:, None] * up
    np.testing.assert_allclose(o, expected, atol=1e-5)
    # the corners: film (0, 0) is the top left, (W, H) the bottom right
    np.testing.assert_allclose(o[-3], EYE - fw / 2 * right + fh / 2 * up, atol=1e-5)
    np.testing.assert_allclose(o[-2], EYE + fw / 2 * right - fh / 2 * up, atol=1e-5)
    # a point in front lands where its projection onto the film says, whatever its depth
    for depth in (0.5, 7.0):
        p = EYE + 0.8 * right - 0.6 * up + depth * fwd
        fx = (p - EYE) @ right / (fw / 2)
        fy = (p - EYE) @ up / (fh / 2)
        px = np.array([[(fx + 1) * W / 2, (1 - fy) * H / 2]])
        o1, d1 = cams.orthographic(px, fw, fh)
        t = (p - o1[0]) @ d1[0]
        np.testing.assert_allclose(o1[0] + t * d1[0], p, atol=1e-5)


@pytest.mark.parametrize("aspect", [1.5, 0.6, 1.0])
def test_fov_axis_conversion(aspect):
    fov = 50.0
    t = math.tan(math.radians(fov / 2))
    ty = {a: tan_half_fov_y(fov, a, aspect) for a in ("x", "y", "diagonal", "smaller", "larger")}
    # each axis's half extent on the unit-distance film is tan(fov/2)
    assert math.isclose(ty["y"], t)
    assert math.isclose(ty["x"] * aspect, t)
    assert math.isclose(math.hypot(ty["diagonal"] * aspect, ty["diagonal"]), t)
    assert math.isclose(ty["smaller"], ty["x"] if aspect < 1 else ty["y"])
    assert math.isclose(ty["larger"], ty["x"] if aspect > 1 else ty["y"])
    with pytest.raises(ValueError, match="fov_axis"):
        tan_half_fov_y(fov, "z", aspect)
    with pytest.raises(ValueError, match="fov"):
        tan_half_fov_y(180.0, "x", aspect)
