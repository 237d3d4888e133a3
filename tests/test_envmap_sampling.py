"""Environment-map importance sampling: worker/envmap_distribution.py and kernels/lights/envmap.cl.

- chi-square of sampled directions, mapped to (u, v) here with the documented
  convention, against the image's luminance × sin θ (exact cell integrals of the
  piecewise-constant density, computed from the image in float64, not from the
  device); the pdf each sample reports equals that density in solid angle;
- the device's solid-angle pdf integrates to 1 over the sphere;
- the direction ↔ (u, v) mapping round-trips, has the axes of Mitsuba 3's envmap
  (+Y up, u = 0 along −Z, u = 1/4 along +X), and with mitsuba importable, looks
  up the same texel as Mitsuba's own envmap emitter for the same direction;
- a rotation (to_world) moves the sampled directions and the pdf with it.
"""

from __future__ import annotations

import numpy as np
import pytest

import kernels
from tests.chi2 import N_TESTS, chi2_test, corrected_alpha
from worker.envmap_distribution import build, sampling_weights

ALPHA = corrected_alpha(n_tests=N_TESTS + 40)

KERNEL = r"""
#include "lights/envmap.cl"
#include "sampling/sobol_owen.cl"

inline Envmap make(float4 r0, float4 r1, float4 r2, int w, int h, __global const float* mc,
                   __global const float* cc, __global const float* pdf) {
    Envmap e;
    e.r0 = r0.xyz; e.r1 = r1.xyz; e.r2 = r2.xyz;
    e.width = w; e.height = h;
    e.marginal_cdf = mc; e.conditional_cdf = cc; e.pdf = pdf;
    return e;
}

__kernel void env_sample_k(float4 r0, float4 r1, float4 r2, int w, int h, __global const float* mc,
                           __global const float* cc, __global const float* pd, uint seed, int n,
                           __global float4* out_d, __global float4* out_uv) {
    int i = get_global_id(0);
    if (i >= n) return;
    Envmap e = make(r0, r1, r2, w, h, mc, cc, pd);
    Sampler s = sampler_start(seed, (uint)i, 0u, 1u);
    float2 u = sampler_next_2d(&s);
    float2 uv;
    float pdf;
    float3 d = envmap_sample(&e, u, &uv, &pdf);
    out_d[i] = (float4)(d, pdf);
    out_uv[i] = (float4)(uv, envmap_pdf(&e, d), 0.0f);
}

// per direction: (u, v) of the local direction, pdf of the world direction; and the direction of (u, v) back
__kernel void env_map_k(float4 r0, float4 r1, float4 r2, int w, int h, __global const float* mc,
                        __global const float* cc, __global const float* pd, int n, __global const float4* dirs,
                        __global float4* out_uv, __global float4* out_back) {
    int i = get_global_id(0);
    if (i >= n) return;
    Envmap e = make(r0, r1, r2, w, h, mc, cc, pd);
    float3 d = dirs[i].xyz;
    float3 l = envmap_to_local(&e, d);
    float2 uv = envmap_dir_to_uv(l);
    float st;
    float3 b = envmap_to_world(&e, envmap_uv_to_dir(uv, &st));
    out_uv[i] = (float4)(uv, envmap_pdf(&e, d), st);
    out_back[i] = (float4)(b, 0.0f);
}
"""


def sky_image(w=24, h=12, seed=3):
    """A test sky: a smooth gradient, a bright 'sun' texel block, a black band (zero density) and noise."""
    rng = np.random.default_rng(seed)
    img = 0.2 + rng.random((h, w, 3))
    img[h // 4, w // 3 : w // 3 + 2] = 40.0  # the sun
    img[h - 2 :, :] = 0.0  # the ground: never sampled
    img[:, :, 1] *= np.linspace(0.5, 2.0, w)[None, :]
    return img.astype(np.float32)


class Env:
    def __init__(self, device, image, rotation=np.eye(3)):
        import pyopencl as cl

        self.device = device
        self.dist = build(image)
        prog = device.program(kernels.source_from_text(KERNEL))
        self.sample_k = cl.Kernel(prog, "env_sample_k")
        self.map_k = cl.Kernel(prog, "env_map_k")
        mf = cl.mem_flags
        buf = lambda a: cl.Buffer(device.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a, np.float32))
        rows = [np.array([*rotation[i], 0.0], np.float32) for i in range(3)]
        d = self.dist
        self.head = [*rows, np.int32(d.width), np.int32(d.height), buf(d.marginal_cdf), buf(d.conditional_cdf), buf(d.pdf)]
        self._buf = buf

    def _outs(self, n, k):
        import pyopencl as cl
        import pyopencl.array as cla

        return [cla.empty(self.device.queue, n, cl.cltypes.float4) for _ in range(k)]

    @staticmethod
    def _np(a):
        g = a.get()
        return np.stack([g["x"], g["y"], g["z"], g["w"]], -1).astype(np.float64)

    def sample(self, n, seed=9):
        o = self._outs(n, 2)
        self.sample_k(
            self.device.queue,
            (self.device.global_size(n),),
            (self.device.local_size,),
            *self.head,
            np.uint32(seed),
            np.int32(n),
            *[x.data for x in o],
        )
        d, uv = (self._np(x) for x in o)
        return d[:, :3], d[:, 3], uv[:, :2], uv[:, 2]

    def map(self, dirs):
        flat = np.zeros((len(dirs), 4), np.float32)
        flat[:, :3] = dirs
        o = self._outs(len(dirs), 2)
        self.map_k(
            self.device.queue,
            (self.device.global_size(len(dirs)),),
            (self.device.local_size,),
            *self.head,
            np.int32(len(dirs)),
            self._buf(flat),
            *[x.data for x in o],
        )
        uvp, back = (self._np(x) for x in o)
        return uvp[:, :2], uvp[:, 2], back[:, :3]


def dir_to_uv_f64(d):
    """The documented convention, written here independently: θ from +Y, φ = atan2(x, −z)."""
    u = np.mod(np.arctan2(d[:, 0], -d[:, 2]) / (2 * np.pi), 1.0)
    v = np.arccos(np.clip(d[:, 1], -1, 1)) / np.pi
    return u, v


def solid_angle_pdf_f64(image, d):
    """luminance × sin θ_row of d's texel, normalised over the unit square, / (2π² sin θ)."""
    f = sampling_weights(image)
    h, w = f.shape
    u, v = dir_to_uv_f64(d)
    p = f[np.minimum((v * h).astype(int), h - 1), np.minimum((u * w).astype(int), w - 1)] * (w * h / f.sum())
    return p / (2 * np.pi**2 * np.sqrt(np.clip(1 - d[:, 1] ** 2, 0, None)))


def random_dirs(n, seed=1):
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def rotation(axis, deg):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    t = np.radians(deg)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


@pytest.mark.parametrize("rot", [None, ("y", 70.0), ("x", 35.0)], ids=["identity", "rot-y70", "rot-x35"])
def test_sampling_chi2_matches_luminance_sin_theta(device, rot):
    image = sky_image()
    R = np.eye(3) if rot is None else rotation({"x": (1, 0, 0), "y": (0, 1, 0)}[rot[0]], rot[1])
    env = Env(device, image, R)
    n = 1_000_000
    d, pdf, uv_dev, pdf_again = env.sample(n)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-5)
    # histogram (u, v) of the local directions, on a grid of 2×2 cells per texel: the density is constant in each
    local = d @ R  # R^T d, row-wise
    u, v = dir_to_uv_f64(local)
    hgt, wid = image.shape[:2]
    obs, _, _ = np.histogram2d(v, u, bins=(2 * hgt, 2 * wid), range=[[0, 1], [0, 1]])
    f = sampling_weights(image)
    expected = n * np.repeat(np.repeat(f / f.sum() / 4.0, 2, axis=0), 2, axis=1)
    assert obs[-4:, :].sum() == 0  # the black ground is never sampled
    result = chi2_test(obs, expected)
    assert result.p_value > ALPHA, f"envmap sampling: {result}"
    # the pdf a sample reports is the image's density in solid angle, and pdf() of the same direction
    ref = solid_angle_pdf_f64(image, local)
    agree = np.isclose(pdf, ref, rtol=1e-3)
    assert agree.mean() > 0.999, f"sample pdf != luminance × sin θ density for {1 - agree.mean():.4%} of samples"
    assert np.isclose(pdf_again, pdf, rtol=1e-3).mean() > 0.999


def test_pdf_integrates_to_one(device):
    image = sky_image()
    env = Env(device, image, rotation((1, 1, 0), 25.0))
    # the midpoint rule over (cos θ, φ) cells of equal solid angle
    nc, nphi = 1000, 2000
    c = -1 + (np.arange(nc) + 0.5) * (2 / nc)
    phi = (np.arange(nphi) + 0.5) * (2 * np.pi / nphi)
    C, P = np.meshgrid(c, phi, indexing="ij")
    s = np.sqrt(1 - C**2)
    dirs = np.stack([s * np.cos(P), s * np.sin(P), C], -1).reshape(-1, 3)
    _, pdf, _ = env.map(dirs)
    total = pdf.sum() * (4 * np.pi / len(dirs))
    assert abs(total - 1.0) < 2e-3, f"∫ pdf dω = {total}"


def test_mapping_round_trip_and_axes(device):
    env = Env(device, sky_image())
    d = random_dirs(20000)
    uv, _, back = env.map(d)
    u, v = dir_to_uv_f64(d)
    np.testing.assert_allclose(uv[:, 1], v, atol=2e-6)
    du = np.abs(uv[:, 0] - u)
    np.testing.assert_array_less(np.minimum(du, 1 - du), 2e-6)
    np.testing.assert_allclose(back, d, atol=2e-5)
    # the axes: +Y is v = 0, -Y is v = 1; u = 0 along -Z, 1/4 along +X, 1/2 along +Z, 3/4 along -X
    axes = np.array([[0, 1, 0], [0, -1, 0], [0, 0, -1], [1, 0, 0], [0, 0, 1], [-1, 0, 0]], float)
    uv, _, _ = env.map(axes)
    np.testing.assert_allclose(uv[0, 1], 0.0, atol=1e-6)
    np.testing.assert_allclose(uv[1, 1], 1.0, atol=1e-6)
    np.testing.assert_allclose(uv[2:, 0], [0.0, 0.25, 0.5, 0.75], atol=1e-6)
    np.testing.assert_allclose(uv[2:, 1], 0.5, atol=1e-6)


def test_black_image_falls_back_to_uniform(device):
    image = np.zeros((8, 16, 3), np.float32)
    env = Env(device, image)
    d, pdf, _, _ = env.sample(20000)
    assert np.all(np.isfinite(pdf)) and np.all(pdf > 0)
    np.testing.assert_allclose(env.dist.pdf, 1.0)


def test_same_directions_as_mitsuba_envmap():
    """Mitsuba's envmap emitter, looking along our mapping's direction of (u, v), returns the texel there.

    Mitsuba interpolates bilinearly, with texel (row j, col i) at u = (i + 0.5) / W,
    v = j / (H - 1) (measured: a single lit texel's response peaks there and falls
    to 0 one texel away); at those points its value is exactly the texel's. So this
    pins the axes, the handedness and the origin of u to Mitsuba's.
    """
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    h, w = 8, 16
    rng = np.random.default_rng(4)
    image = rng.random((h, w, 3)).astype(np.float32) + 0.1
    emitter = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(image)})
    for j in range(1, h - 1):  # rows 0 and H - 1 sit on the poles, where u means nothing
        for i in range(w):
            u, v = (i + 0.5) / w, j / (h - 1)
            th, ph = np.pi * v, 2 * np.pi * u
            d = np.array([np.sin(th) * np.sin(ph), np.cos(th), -np.sin(th) * np.cos(ph)])  # envmap.cl's envmap_uv_to_dir
            si = mi.SurfaceInteraction3f()
            si.wi = mi.Vector3f(*(-d))  # Mitsuba looks the emitter up along -wi
            value = np.array(emitter.eval(si))
            np.testing.assert_allclose(value, image[j, i], rtol=2e-4, atol=1e-6, err_msg=f"texel (row {j}, col {i})")
