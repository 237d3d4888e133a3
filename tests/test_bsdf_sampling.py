"""The BSDFs' sampling routines, run on the device.

Glossy and diffuse lobes: chi-square of sampled directions against each
BSDF's own pdf, and weight == eval / pdf for every sample. Delta lobes
(mirror, conductor, dielectric): the reflect / refract choice frequency
against an independent float64 Fresnel, the reflection law and Snell's law.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import kernels
from service.scene.materials import BlinnPhong, Conductor, Dielectric, Diffuse, Mirror
from tests.chi2 import SphericalDomain, chi2_test, corrected_alpha
from worker.scene_compile import material_record

KERNEL = r"""
#include "bsdfs/bsdf.cl"
#include "sampling/sobol_owen.cl"

__kernel void bsdf_sample_k(__global const float4* mat, float4 wo, float eta, uint seed, int n,
                            __global float4* out_wi, __global float4* out_w) {
    int i = get_global_id(0);
    if (i >= n) return;
    Material m = material_load(mat, 0);
    Sampler s = sampler_start(seed, (uint)i, 0u, 1u);
    float u_lobe = sampler_next_1d(&s);
    float2 u = sampler_next_2d(&s);
    BsdfSample bs;
    int ok = bsdf_sample(&m, wo.xyz, u_lobe, u, eta, &bs);
    out_wi[i] = ok ? (float4)(bs.wi, bs.pdf) : (float4)(0.0f);
    out_w[i] = ok ? (float4)(bs.weight, (float)bs.delta) : (float4)(0.0f, 0.0f, 0.0f, -1.0f);
}

__kernel void bsdf_eval_k(__global const float4* mat, float4 wo, int n, __global const float4* wi,
                          __global float4* out) {
    int i = get_global_id(0);
    if (i >= n) return;
    Material m = material_load(mat, 0);
    float3 w = wi[i].xyz;
    out[i] = (float4)(bsdf_eval(&m, wo.xyz, w), bsdf_pdf(&m, wo.xyz, w));
}
"""

N = 1_000_000


class BsdfProgram:
    def __init__(self, program):
        import pyopencl as cl

        self.bsdf_sample_k = cl.Kernel(program, "bsdf_sample_k")
        self.bsdf_eval_k = cl.Kernel(program, "bsdf_eval_k")


@pytest.fixture(scope="module")
def program(device):
    return BsdfProgram(device.program(kernels.source_from_text(KERNEL)))


def _mat_buffer(device, material):
    import pyopencl as cl

    rec = material_record(material).astype(np.float32)
    return cl.Buffer(device.ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=rec)


def _wo(theta_deg):
    t = np.radians(theta_deg)
    return np.array([np.sin(t), 0.0, np.cos(t), 0.0], np.float32)


def sample(device, program, material, wo, eta=1.0, n=N, seed=3):
    import pyopencl as cl
    import pyopencl.array as cla

    wi = cla.empty(device.queue, n, cl.cltypes.float4)
    w = cla.empty(device.queue, n, cl.cltypes.float4)
    program.bsdf_sample_k(
        device.queue,
        (device.global_size(n),),
        (device.local_size,),
        _mat_buffer(device, material),
        wo,
        np.float32(eta),
        np.uint32(seed),
        np.int32(n),
        wi.data,
        w.data,
    )
    a, b = wi.get(), w.get()
    as3 = lambda x: np.stack([x["x"], x["y"], x["z"]], -1).astype(np.float64)
    return as3(a), a["w"].astype(np.float64), as3(b), b["w"].astype(np.float64)


def evaluate(device, program, material, wo, dirs):
    import pyopencl as cl
    import pyopencl.array as cla

    flat = np.zeros((dirs.reshape(-1, 3).shape[0], 4), np.float32)
    flat[:, :3] = dirs.reshape(-1, 3)
    buf = cla.to_device(device.queue, flat.view(cl.cltypes.float4).ravel())
    out = cla.empty(device.queue, len(flat), cl.cltypes.float4)
    program.bsdf_eval_k(
        device.queue,
        (device.global_size(len(flat)),),
        (device.local_size,),
        _mat_buffer(device, material),
        wo,
        np.int32(len(flat)),
        buf.data,
        out.data,
    )
    o = out.get()
    f = np.stack([o["x"], o["y"], o["z"]], -1).reshape(dirs.shape[:-1] + (3,)).astype(np.float64)
    return f, o["w"].reshape(dirs.shape[:-1]).astype(np.float64)


GLOSSY = [
    ("diffuse_0", Diffuse(reflectance=(0.8, 0.5, 0.2)), 0.0),
    ("diffuse_70", Diffuse(reflectance=0.5), 70.0),
    ("blinn_n10_30", BlinnPhong(kd=0.3, ks=0.6, exponent=10.0), 30.0),
    ("blinn_n200_60", BlinnPhong(kd=0.1, ks=0.8, exponent=200.0), 60.0),
    ("blinn_n50_85", BlinnPhong(kd=0.4, ks=0.4, exponent=50.0), 85.0),
]


@pytest.mark.parametrize("name,material,theta", GLOSSY, ids=[g[0] for g in GLOSSY])
def test_glossy_sampling_chi2(device, program, name, material, theta):
    wo = _wo(theta)
    wi, pdf, weight, delta = sample(device, program, material, wo)
    ok = delta >= 0
    domain = SphericalDomain(res=(40, 80))
    observed = domain.histogram(wi[ok])
    nodes, weights = domain.quadrature()
    _, pdf_nodes = evaluate(device, program, material, wo, nodes)
    expected = N * (pdf_nodes * weights).sum(-1)
    result = chi2_test(observed, expected)
    assert result.passed, f"{name}: {result}"
    # The sample's weight is eval/pdf of the same direction, and its pdf is pdf().
    f, pdf_eval = evaluate(device, program, material, wo, wi[ok][:20000])
    np.testing.assert_allclose(pdf[ok][:20000], pdf_eval, rtol=2e-3, atol=1e-6)
    np.testing.assert_allclose(weight[ok][:20000], f / pdf_eval[:, None], rtol=2e-3, atol=1e-5)


def test_diffuse_weight_is_albedo(device, program):
    rho = (0.8, 0.5, 0.2)
    _, _, weight, delta = sample(device, program, Diffuse(reflectance=rho), _wo(40.0), n=10000)
    assert np.all(delta == 0)
    np.testing.assert_allclose(weight, np.broadcast_to(rho, weight.shape), rtol=1e-6)


def fresnel_dielectric_f64(cos_i, eta):
    sin2_t = (1 - cos_i**2) / eta**2
    if sin2_t >= 1:
        return 1.0
    cos_t = np.sqrt(1 - sin2_t)
    rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    return 0.5 * (rs**2 + rp**2)


def fresnel_conductor_f64(cos_i, eta, k):
    """|r_s|^2 and |r_p|^2 of a complex index n = eta + ik, averaged (independent complex form)."""
    n = eta + 1j * k
    sin2 = 1 - cos_i**2
    root = np.sqrt(n**2 - sin2)
    rs = (cos_i - root) / (cos_i + root)
    rp = (n**2 * cos_i - root) / (n**2 * cos_i + root)
    return 0.5 * (abs(rs) ** 2 + abs(rp) ** 2)


@pytest.mark.parametrize("theta,entering", [(0.0, True), (45.0, True), (80.0, True), (20.0, False), (50.0, False)])
def test_dielectric_choice_and_directions(device, program, theta, entering):
    ior = 1.5
    eta = ior if entering else 1 / ior
    wo = _wo(theta)
    n = 200_000
    wi, pdf, weight, delta = sample(device, program, Dielectric(ior=ior), wo, eta=eta, n=n)
    assert np.all(delta == 1)
    F = fresnel_dielectric_f64(np.cos(np.radians(theta)), eta)
    reflected = wi[:, 2] > 0
    k = int(reflected.sum())
    # Two-sided binomial test of the reflection frequency against F.
    if 0.0 < F < 1.0:
        p = stats.binomtest(k, n, F).pvalue
        assert p > corrected_alpha(), f"reflected {k / n:.4f} of samples, Fresnel F = {F:.4f} (p = {p:.3g})"
    else:
        assert k == n
    w_o = wo[:3].astype(np.float64)
    np.testing.assert_allclose(wi[reflected], np.broadcast_to([-w_o[0], -w_o[1], w_o[2]], wi[reflected].shape), atol=1e-6)
    if (~reflected).any():
        t = wi[~reflected]
        sin_i = np.hypot(w_o[0], w_o[1])
        sin_t = np.hypot(t[:, 0], t[:, 1])
        np.testing.assert_allclose(sin_i, eta * sin_t, rtol=1e-5, atol=1e-6)  # Snell: n_i sin_i = n_t sin_t
        np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-6)
        np.testing.assert_allclose(weight[~reflected], 1.0 / eta**2, rtol=1e-5)  # radiance scaling
    np.testing.assert_allclose(weight[reflected], 1.0, rtol=1e-6)


def test_total_internal_reflection(device, program):
    theta = 60.0  # beyond the critical angle asin(1/1.5) = 41.8 deg, from inside
    wi, _, weight, _ = sample(device, program, Dielectric(ior=1.5), _wo(theta), eta=1 / 1.5, n=10000)
    assert np.all(wi[:, 2] > 0)
    np.testing.assert_allclose(weight, 1.0)


@pytest.mark.parametrize("theta", [0.0, 30.0, 60.0, 85.0])
def test_conductor_and_mirror(device, program, theta):
    wo = _wo(theta)
    gold = Conductor()
    wi, _, weight, delta = sample(device, program, gold, wo, n=1000)
    assert np.all(delta == 1)
    expected = [fresnel_conductor_f64(np.cos(np.radians(theta)), e, k) for e, k in zip(gold.eta, gold.k, strict=False)]
    np.testing.assert_allclose(weight, np.broadcast_to(expected, weight.shape), rtol=1e-4)
    np.testing.assert_allclose(wi, np.broadcast_to([-wo[0], -wo[1], wo[2]], wi.shape), atol=1e-6)
    wi, _, weight, _ = sample(device, program, Mirror(reflectance=(0.9, 0.8, 0.7)), wo, n=1000)
    np.testing.assert_allclose(weight, np.broadcast_to((0.9, 0.8, 0.7), weight.shape), rtol=1e-6)
