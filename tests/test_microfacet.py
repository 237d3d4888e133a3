"""The GGX microfacet distribution and the BSDFs built on it, run on the device (Beckmann: test_microfacet_beckmann.py,
with this file's kernels).

- D is normalised over projected area and the visible-normal density D_wo
  integrates to 1 (numeric quadrature of the device's own functions), and D and
  Lambda equal independent float64 formulas (the tan θ form of Heitz 2014);
- chi-square (α = 0.01, Šidák-corrected) of visible-normal sampling and of every
  new BSDF's sample() against its pdf(), at several roughnesses and incident
  angles, anisotropic cases included; weight == eval / pdf and the sample's pdf ==
  pdf() per sample;
- reciprocity of the reflective BSDFs, f(wo, wi) / cos θi == f(wi, wo) / cos θo,
  and the η² rule of the rough dielectric's refraction;
- the white furnace: a rough conductor with F = 1 reflects exactly the
  single-scattering albedo ∫ D G1(wo) G1(wi) / (4 cos θo) dωi (the separable Smith
  term the BSDFs use, as Mitsuba does), integrated here in float64;
- the thin dielectric's reflect / transmit choice against the summed series.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import kernels
from tests.chi2 import N_TESTS, SphericalDomain, chi2_test, corrected_alpha
from worker.fresnel_diffuse import diffuse_fresnel_reflectance
from worker.fresnel_diffuse import fresnel_dielectric as fresnel_f64
from worker.rough_coat_transmittance import rough_coat

KERNEL = r"""
#include "bsdfs/bsdf.cl"
#include "bsdfs/microfacet.cl"
#include "bsdfs/rough_conductor.cl"
#include "bsdfs/rough_dielectric.cl"
#include "bsdfs/thin_dielectric.cl"
#include "bsdfs/rough_plastic.cl"
#include "bsdfs/gltf_pbr.cl"
#include "sampling/sobol_owen.cl"

// p: ax, ay, eta, fdr, c0 (4-6), c1 (7-9), c2 (10-12), metallic, roughness, beckmann (0 or 1), coat table's index (its 64 floats follow)
#define K_COND_IOR 0
#define K_COND_F82 1
#define K_DIELECTRIC 2
#define K_PLASTIC 3
#define K_GLTF 4
#define K_THIN 5

inline float3 P3(__global const float* p, int i) { return (float3)(p[i], p[i + 1], p[i + 2]); }
inline int BECK(__global const float* p) { return p[15] != 0.0f; }

inline ConductorFresnel cond(int kind, __global const float* p) {
    ConductorFresnel f;
    f.mode = kind == K_COND_IOR ? CONDUCTOR_FRESNEL_IOR : CONDUCTOR_FRESNEL_F82;
    f.c0 = P3(p, 4); f.c1 = P3(p, 7); f.scale = P3(p, 10);
    return f;
}
inline RoughPlastic plastic(__global const float* p) {
    RoughPlastic r;
    r.ax = p[0]; r.ay = p[1]; r.beckmann = BECK(p); r.eta = p[2]; r.fdr_int = p[3]; r.rho = P3(p, 4); r.ks = P3(p, 7);
    r.tables = p; r.coat_at = (int)p[16];  // p[16]: where in p the coat's table lies, or 0 (the smooth coat)
    return r;
}
inline GltfPbr gltf(__global const float* p) {
    GltfPbr g = gltf_pbr_make(P3(p, 4), p[13], p[14]);
    return g;
}

__kernel void bsdf_sample_k(int kind, __global const float* p, float4 wo, uint seed, int n,
                            __global float4* out_wi, __global float4* out_w) {
    int i = get_global_id(0);
    if (i >= n) return;
    Sampler s = sampler_start(seed, (uint)i, 0u, 1u);
    float u_lobe = sampler_next_1d(&s);
    float2 u = sampler_next_2d(&s);
    BsdfSample bs;
    bs.wi = bs.weight = (float3)(0.0f); bs.pdf = 0.0f; bs.delta = 0; bs.eta = 1.0f;
    int ok = 0;
    float3 w = wo.xyz;
    if (kind == K_COND_IOR || kind == K_COND_F82) {
        ConductorFresnel f = cond(kind, p);
        ok = rough_conductor_sample(w, u, p[0], p[1], BECK(p), &f, &bs);
    } else if (kind == K_DIELECTRIC) {
        ok = rough_dielectric_sample(w, u_lobe, u, p[0], p[1], BECK(p), p[2], P3(p, 4), P3(p, 7), &bs);
    } else if (kind == K_PLASTIC) {
        RoughPlastic r = plastic(p);
        ok = rough_plastic_sample(&r, w, u_lobe, u, &bs);
    } else if (kind == K_GLTF) {
        GltfPbr g = gltf(p);
        ok = gltf_pbr_sample(&g, w, u_lobe, u, &bs);
    } else {
        ok = thin_dielectric_sample(w, u_lobe, p[2], P3(p, 4), P3(p, 7), &bs);
    }
    out_wi[i] = ok ? (float4)(bs.wi, bs.pdf) : (float4)(0.0f);
    out_w[i] = ok ? (float4)(bs.weight, bs.eta) : (float4)(0.0f, 0.0f, 0.0f, -1.0f);
}

__kernel void bsdf_eval_k(int kind, __global const float* p, float4 wo, int n, __global const float4* wi,
                          __global float4* out) {
    int i = get_global_id(0);
    if (i >= n) return;
    float3 w = wo.xyz, v = wi[i].xyz;
    float3 f = (float3)(0.0f);
    float pdf = 0.0f;
    if (kind == K_COND_IOR || kind == K_COND_F82) {
        ConductorFresnel c = cond(kind, p);
        f = rough_conductor_eval(w, v, p[0], p[1], BECK(p), &c);
        pdf = rough_conductor_pdf(w, v, p[0], p[1], BECK(p));
    } else if (kind == K_DIELECTRIC) {
        f = rough_dielectric_eval(w, v, p[0], p[1], BECK(p), p[2], P3(p, 4), P3(p, 7));
        pdf = rough_dielectric_pdf(w, v, p[0], p[1], BECK(p), p[2]);
    } else if (kind == K_PLASTIC) {
        RoughPlastic r = plastic(p);
        f = rough_plastic_eval(&r, w, v);
        pdf = rough_plastic_pdf(&r, w, v);
    } else if (kind == K_GLTF) {
        GltfPbr g = gltf(p);
        f = gltf_pbr_eval(&g, w, v);
        pdf = gltf_pbr_pdf(&g, w, v);
    }
    out[i] = (float4)(f, pdf);
}

__kernel void vndf_sample_k(float4 wo, float ax, float ay, int beckmann, uint seed, int n, __global float4* out) {
    int i = get_global_id(0);
    if (i >= n) return;
    Sampler s = sampler_start(seed, (uint)i, 0u, 1u);
    float2 u = sampler_next_2d(&s);
    float3 h = microfacet_sample_visible(wo.xyz, u, ax, ay, beckmann);
    out[i] = (float4)(h, microfacet_visible_pdf(wo.xyz, h, ax, ay, beckmann));
}

// the F82-tint Fresnel of p's c0 = F0, c1 = tint at cos = cs[i]
__kernel void f82_k(__global const float* p, int n, __global const float* cs, __global float4* out) {
    int i = get_global_id(0);
    if (i >= n) return;
    ConductorFresnel f = cond(K_COND_F82, p);
    out[i] = (float4)(conductor_fresnel_eval(&f, cs[i]), 0.0f);
}

// (D(h), D_wo(h), Lambda(h as a direction), G2(wo, h as wi))
__kernel void ggx_terms_k(float4 wo, float ax, float ay, int n, __global const float4* hs, __global float4* out) {
    int i = get_global_id(0);
    if (i >= n) return;
    float3 h = hs[i].xyz;
    out[i] = (float4)(ggx_D(h, ax, ay), ggx_visible_pdf(wo.xyz, h, ax, ay), ggx_lambda(h, ax, ay), ggx_G2(wo.xyz, h, ax, ay));
}

// (D(h), D_wo(h), G1(h as a direction), microfacet_D(h) with the switch on) of Beckmann
__kernel void beckmann_terms_k(float4 wo, float ax, float ay, int n, __global const float4* hs, __global float4* out) {
    int i = get_global_id(0);
    if (i >= n) return;
    float3 h = hs[i].xyz;
    out[i] = (float4)(beckmann_D(h, ax, ay), beckmann_visible_pdf(wo.xyz, h, ax, ay), beckmann_G1(h, ax, ay),
                      microfacet_D(h, ax, ay, 1));
}

// the visible normal for the given u (xy of us[i]) and its pdf
__kernel void vndf_at_k(float4 wo, float ax, float ay, int beckmann, int n, __global const float4* us, __global float4* out) {
    int i = get_global_id(0);
    if (i >= n) return;
    float3 h = microfacet_sample_visible(wo.xyz, us[i].xy, ax, ay, beckmann);
    out[i] = (float4)(h, microfacet_visible_pdf(wo.xyz, h, ax, ay, beckmann));
}

__kernel void erf_k(int n, __global const float* x, __global float4* out) {
    int i = get_global_id(0);
    if (i >= n) return;
    out[i] = (float4)(lf_erf(x[i]), lf_erfinv(x[i]), 0.0f, 0.0f);
}
"""

N = 1_000_000
# every chi-square test in this file and the suite's others share the Šidák correction
N_CHI2_HERE = 42  # BSDFS and VNDF
ALPHA = corrected_alpha(n_tests=N_TESTS + N_CHI2_HERE)

COND_IOR, COND_F82, DIELECTRIC, PLASTIC, GLTF, THIN = range(6)
GOLD = ((0.143036, 0.3753071, 1.442045), (3.982997, 2.385556, 1.603359))  # Mitsuba's Au (conductor_presets)


def params(ax=0.3, ay=None, eta=1.5, fdr=0.0, c0=(1, 1, 1), c1=(1, 1, 1), c2=(1, 1, 1), metallic=0.0, roughness=0.5, beckmann=False):
    ay = ax if ay is None else ay
    return np.array([ax, ay, eta, fdr, *c0, *c1, *c2, metallic, roughness, float(beckmann), 0.0], np.float32)


def coat_params(ax=0.3, eta=1.5, c0=(0.7, 0.3, 0.1), c1=(1, 1, 1)):
    """A rough plastic's params with its rough coat (worker/rough_coat_transmittance.py): the
    internal reflectance as fdr, the transmittance table after the 17 params (p[16] = 17)."""
    coat = rough_coat("ggx", ax, eta)
    p = params(ax=ax, eta=eta, fdr=coat.internal_reflectance, c0=c0, c1=c1)
    p[16] = 17
    return np.concatenate([p, coat.table.astype(np.float32)])


class Program:
    def __init__(self, device):
        import pyopencl as cl

        self.device = device
        program = device.program(kernels.source_from_text(KERNEL))
        self.sample_k = cl.Kernel(program, "bsdf_sample_k")
        self.eval_k = cl.Kernel(program, "bsdf_eval_k")
        self.vndf_k = cl.Kernel(program, "vndf_sample_k")
        self.terms_k = cl.Kernel(program, "ggx_terms_k")
        self.f82_k = cl.Kernel(program, "f82_k")
        self.beckmann_k = cl.Kernel(program, "beckmann_terms_k")
        self.erf_k = cl.Kernel(program, "erf_k")
        self.vndf_at_k = cl.Kernel(program, "vndf_at_k")

    def _buf(self, a):
        import pyopencl as cl

        return cl.Buffer(self.device.ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))

    def _dirs(self, dirs):
        flat = np.zeros((dirs.reshape(-1, 3).shape[0], 4), np.float32)
        flat[:, :3] = dirs.reshape(-1, 3)
        return flat

    def _run(self, kernel, n, *args):
        import pyopencl as cl
        import pyopencl.array as cla

        outs = [cla.empty(self.device.queue, n, cl.cltypes.float4) for _ in range(kernel.num_args - len(args))]
        kernel(self.device.queue, (self.device.global_size(n),), (self.device.local_size,), *args, *[o.data for o in outs])
        got = [o.get() for o in outs]
        return [np.stack([g["x"], g["y"], g["z"], g["w"]], -1).astype(np.float64) for g in got]

    def sample(self, kind, p, wo, n=N, seed=7):
        wi, w = self._run(self.sample_k, n, np.int32(kind), self._buf(p), wo, np.uint32(seed), np.int32(n))
        return wi[:, :3], wi[:, 3], w[:, :3], w[:, 3]  # wi, pdf, weight, eta (-1: no sample)

    def eval(self, kind, p, wo, dirs):
        flat = self._dirs(dirs)
        (o,) = self._run(self.eval_k, len(flat), np.int32(kind), self._buf(p), wo, np.int32(len(flat)), self._buf(flat))
        return o[:, :3].reshape(dirs.shape[:-1] + (3,)), o[:, 3].reshape(dirs.shape[:-1])

    def vndf(self, wo, ax, ay, n=N, seed=5, beckmann=False):
        (o,) = self._run(self.vndf_k, n, wo, np.float32(ax), np.float32(ay), np.int32(beckmann), np.uint32(seed), np.int32(n))
        return o[:, :3], o[:, 3]

    def f82(self, p, cos):
        (o,) = self._run(self.f82_k, len(cos), self._buf(p), np.int32(len(cos)), self._buf(np.asarray(cos, np.float32)))
        return o[:, :3]

    def terms(self, wo, ax, ay, hs):
        flat = self._dirs(hs)
        (o,) = self._run(self.terms_k, len(flat), wo, np.float32(ax), np.float32(ay), np.int32(len(flat)), self._buf(flat))
        return o.reshape(hs.shape[:-1] + (4,))

    def beckmann_terms(self, wo, ax, ay, hs):
        """(D(h), D_wo(h), G1(h as a direction), the dispatched D) of the Beckmann distribution, per direction of hs."""
        flat = self._dirs(hs)
        (o,) = self._run(self.beckmann_k, len(flat), wo, np.float32(ax), np.float32(ay), np.int32(len(flat)), self._buf(flat))
        return o.reshape(hs.shape[:-1] + (4,))

    def vndf_at(self, wo, ax, ay, us, beckmann=True):
        """The visible normals (and their pdf) that microfacet_sample_visible draws for the given (n, 2) samples."""
        flat = np.zeros((len(us), 4), np.float32)
        flat[:, :2] = us
        args = (wo, np.float32(ax), np.float32(ay), np.int32(beckmann), np.int32(len(us)), self._buf(flat))
        (o,) = self._run(self.vndf_at_k, len(us), *args)
        return o[:, :3], o[:, 3]

    def erf(self, x):
        """(erf(x), erfinv(x)) of core/erf.cl, per x."""
        (o,) = self._run(self.erf_k, len(x), np.int32(len(x)), self._buf(np.asarray(x, np.float32)))
        return o[:, 0], o[:, 1]


@pytest.fixture(scope="module")
def prog(device):
    return Program(device)


def _wo(theta_deg, phi_deg=0.0):
    t, f = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(f), np.sin(t) * np.sin(f), np.cos(t), 0.0], np.float32)


# ---- float64 references, written independently of the kernel (tan θ forms) ----


def ggx_D_f64(h, ax, ay):
    cos = h[..., 2]
    sin2 = np.clip(1 - cos**2, 0, None)
    phi = np.arctan2(h[..., 1], h[..., 0])
    tan2 = sin2 / np.maximum(cos**2, 1e-300)
    e = tan2 * (np.cos(phi) ** 2 / ax**2 + np.sin(phi) ** 2 / ay**2)
    return np.where(cos > 0, 1.0 / (np.pi * ax * ay * np.maximum(cos, 1e-300) ** 4 * (1 + e) ** 2), 0.0)


def ggx_lambda_f64(w, ax, ay):
    cos = w[..., 2]
    phi = np.arctan2(w[..., 1], w[..., 0])
    alpha = np.sqrt(np.cos(phi) ** 2 * ax**2 + np.sin(phi) ** 2 * ay**2)  # the projected roughness
    tan = np.sqrt(np.clip(1 - cos**2, 0, None)) / np.abs(cos)
    a = 1.0 / (alpha * tan)
    return (-1 + np.sqrt(1 + 1 / a**2)) / 2


def hemisphere_quadrature(n_theta_cells=60, n_phi=96, order=8, theta_min=1e-5):
    """Nodes (directions) and weights of ∫ over the upper hemisphere dω, dense near the pole (peaked D)."""
    x, w = np.polynomial.legendre.leggauss(order)
    edges = np.concatenate([[0.0], np.geomspace(theta_min, np.pi / 2, n_theta_cells)])
    a, b = edges[:-1, None], edges[1:, None]
    th = (0.5 * (b - a) * x + 0.5 * (b + a)).ravel()
    wt = (0.5 * (b - a) * w).ravel() * np.sin(th)
    ph = (np.arange(n_phi) + 0.5) * (2 * np.pi / n_phi)  # periodic: the midpoint rule is spectrally accurate
    T, P = np.meshgrid(th, ph, indexing="ij")
    d = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1)
    return d, wt[:, None] * np.full(n_phi, 2 * np.pi / n_phi)[None, :]


ROUGH = [(0.1, 0.1), (0.3, 0.3), (0.7, 0.7), (0.1, 0.4), (0.6, 0.15)]


@pytest.mark.parametrize("ax,ay", ROUGH)
def test_ggx_terms_match_float64_and_normalise(prog, ax, ay):
    wo = _wo(50.0, 30.0)
    d, w = hemisphere_quadrature()
    t = prog.terms(wo, ax, ay, d)
    D, vis, lam = t[..., 0], t[..., 1], t[..., 2]
    np.testing.assert_allclose(D, ggx_D_f64(d, ax, ay), rtol=2e-5, atol=1e-6)
    mid = d[..., 2] > 1e-3
    np.testing.assert_allclose(lam[mid], ggx_lambda_f64(d[mid], ax, ay), rtol=1e-4, atol=1e-6)
    # ∫ D(h) cos θh dh = 1 (projected area), and the visible-normal density integrates to 1
    assert abs(np.sum(D * d[..., 2] * w) - 1.0) < 1e-3
    assert abs(np.sum(vis * w) - 1.0) < 1e-3


VNDF = [(a, theta) for a in (0.1, 0.3, 0.7) for theta in (10.0, 45.0, 80.0)] + [((0.1, 0.5), 45.0), ((0.6, 0.15), 70.0)]


def _chi2_directions(samples, n_drawn, pdf_of):
    """Chi-square of the directions that n_drawn draws gave (failed draws left out: pdf's mass falls short by as much)."""
    domain = SphericalDomain(res=(40, 80))
    observed = domain.histogram(samples)
    nodes, weights = domain.quadrature(order=16)  # peaked lobes (alpha = 0.1) need the higher order
    expected = n_drawn * (pdf_of(nodes) * weights).sum(-1)
    return chi2_test(observed, expected)


@pytest.mark.parametrize("alpha,theta", VNDF, ids=[f"a{a}-t{t:g}" for a, t in VNDF])
def test_visible_normal_sampling_chi2(prog, alpha, theta):
    ax, ay = alpha if isinstance(alpha, tuple) else (alpha, alpha)
    wo = _wo(theta, 20.0)
    h, pdf = prog.vndf(wo, ax, ay)
    assert np.all(h[:, 2] >= 0)
    result = _chi2_directions(h, len(h), lambda nodes: prog.terms(wo, ax, ay, nodes)[..., 1])
    assert result.p_value > ALPHA, f"VNDF ax={ax} ay={ay} theta={theta}: {result}"
    np.testing.assert_allclose(pdf[:20000], prog.terms(wo, ax, ay, h[:20000])[..., 1], rtol=1e-4)


GOLD_P = dict(c0=GOLD[0], c1=GOLD[1], c2=(1, 1, 1))
BSDFS = (
    [(f"conductor-a{a}-t{t:g}", COND_IOR, params(ax=a, **GOLD_P), t) for a in (0.1, 0.3, 0.7) for t in (10.0, 45.0, 80.0)]
    + [
        ("conductor-aniso-0.1x0.5-t45", COND_IOR, params(ax=0.1, ay=0.5, **GOLD_P), 45.0),
        ("conductor-aniso-0.6x0.15-t70", COND_IOR, params(ax=0.6, ay=0.15, **GOLD_P), 70.0),
        ("conductor-f82-a0.3-t60", COND_F82, params(ax=0.3, c0=(0.9, 0.6, 0.3), c1=(0.8, 0.9, 1.0), c2=(1, 1, 1)), 60.0),
    ]
    + [(f"dielectric-a{a}-t{t:g}", DIELECTRIC, params(ax=a, eta=1.5), t) for a in (0.1, 0.3, 0.7) for t in (10.0, 45.0, 80.0)]
    + [
        ("dielectric-inside-a0.3-t20", DIELECTRIC, params(ax=0.3, eta=1.5), 160.0),
        ("dielectric-inside-a0.7-t60", DIELECTRIC, params(ax=0.7, eta=1.5), 120.0),
        ("dielectric-aniso-t45", DIELECTRIC, params(ax=0.15, ay=0.45, eta=1.33), 45.0),
    ]
    + [
        (f"plastic-a{a}-t{t:g}", PLASTIC, params(ax=a, eta=1.5, fdr=diffuse_fresnel_reflectance(1 / 1.5), c0=(0.7, 0.3, 0.1)), t)
        for a, t in ((0.1, 10.0), (0.3, 45.0), (0.7, 80.0))
    ]
    + [("plastic-rough-coat-a0.4-t70", PLASTIC, coat_params(ax=0.4), 70.0)]
    + [
        (f"gltf-r{r}-m{m}-t{t:g}", GLTF, params(c0=(0.9, 0.5, 0.2), metallic=m, roughness=r), t)
        for r, m, t in ((0.3, 0.0, 10.0), (0.55, 1.0, 45.0), (0.85, 0.5, 80.0))
    ]
)


@pytest.mark.parametrize("name,kind,p,theta", BSDFS, ids=[b[0] for b in BSDFS])
def test_bsdf_sampling_chi2(prog, name, kind, p, theta):
    wo = _wo(theta, 35.0)
    wi, pdf, weight, eta = prog.sample(kind, p, wo)
    ok = eta >= 0
    assert ok.mean() > 0.5, f"{name}: only {ok.mean():.3f} of samples succeeded"
    result = _chi2_directions(wi[ok], len(wi), lambda nodes: prog.eval(kind, p, wo, nodes)[1])
    assert result.p_value > ALPHA, f"{name}: {result}"
    # per sample: pdf == pdf(), weight == eval / pdf
    f, pdf_eval = prog.eval(kind, p, wo, wi[ok][:20000])
    np.testing.assert_allclose(pdf[ok][:20000], pdf_eval, rtol=2e-3, atol=1e-6)
    np.testing.assert_allclose(weight[ok][:20000], f / pdf_eval[:, None], rtol=2e-3, atol=1e-5)
    # the mass sample() misses (masking, TIR-free losses) is what pdf() leaves out of the sphere
    nodes, wts = SphericalDomain(res=(40, 80)).quadrature(order=16)
    total = (prog.eval(kind, p, wo, nodes)[1] * wts).sum()
    assert abs(total - ok.mean()) < 5e-3, f"{name}: ∫pdf = {total:.4f}, sample success rate {ok.mean():.4f}"


def _random_dirs(rng, n, lower=False):
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:, 2] = np.abs(v[:, 2]) * (-1 if lower else 1)
    return v[np.abs(v[:, 2]) > 0.05]


RECIPROCAL = [
    ("conductor", COND_IOR, params(ax=0.25, ay=0.6, **GOLD_P)),
    ("conductor-f82", COND_F82, params(ax=0.4, c0=(0.9, 0.6, 0.3), c1=(0.8, 0.9, 1.0))),
    ("plastic", PLASTIC, params(ax=0.3, eta=1.5, fdr=diffuse_fresnel_reflectance(1 / 1.5), c0=(0.7, 0.3, 0.1))),
    ("plastic-rough-coat", PLASTIC, coat_params(ax=0.3)),
    ("gltf", GLTF, params(c0=(0.9, 0.5, 0.2), metallic=0.4, roughness=0.5)),
    ("dielectric-reflection", DIELECTRIC, params(ax=0.3, ay=0.5, eta=1.5)),
]


@pytest.mark.parametrize("name,kind,p", RECIPROCAL, ids=[r[0] for r in RECIPROCAL])
def test_reciprocity(prog, name, kind, p):
    rng = np.random.default_rng(11)
    a, b = _random_dirs(rng, 200), _random_dirs(rng, 400)[:200]
    n = min(len(a), len(b))
    fab = np.array([prog.eval(kind, p, np.array([*a[i], 0], np.float32), b[i : i + 1])[0][0] for i in range(n)])
    fba = np.array([prog.eval(kind, p, np.array([*b[i], 0], np.float32), a[i : i + 1])[0][0] for i in range(n)])
    # eval returns f |cos θi|: compare f itself
    f1 = fab / np.abs(b[:n, 2:3])
    f2 = fba / np.abs(a[:n, 2:3])
    assert np.all(f1 > 0)
    np.testing.assert_allclose(f1, f2, rtol=2e-3, atol=1e-6)


def test_dielectric_refraction_eta_squared_rule(prog):
    """Veach's rule for the radiance BSDF across an index change: f(wo, wi) / η(wo)² == f(wi, wo) / η(wi)²."""
    eta = 1.5
    p = params(ax=0.35, ay=0.2, eta=eta)
    rng = np.random.default_rng(12)
    up, down = _random_dirs(rng, 1500), _random_dirs(rng, 1500, lower=True)
    n = min(len(up), len(down))
    r1, r2 = [], []
    for i in range(n):
        f_ud = prog.eval(DIELECTRIC, p, np.array([*up[i], 0], np.float32), down[i : i + 1])[0][0] / abs(down[i, 2])
        f_du = prog.eval(DIELECTRIC, p, np.array([*down[i], 0], np.float32), up[i : i + 1])[0][0] / abs(up[i, 2])
        r1.append(f_ud / 1.0**2)  # wo outside (η = 1), wi inside (η = eta)
        r2.append(f_du / eta**2)
    r1, r2 = np.array(r1), np.array(r2)
    live = r1[:, 0] > 1e-4
    assert live.sum() > 100  # pairs with a refracting microfacet facing both
    np.testing.assert_allclose(r1[live], r2[live], rtol=3e-3, atol=1e-7)


def single_scattering_albedo_f64(theta_o, ax, ay):
    """∫ D(h) G1(wo) G1(wi) / (4 cos θo) dωi over wi.z > 0, as an integral over h (dωi = 4 (wo·h) dωh), float64."""
    wo = np.array([np.sin(theta_o), 0.0, np.cos(theta_o)])
    h, w = hemisphere_quadrature(n_theta_cells=120, n_phi=256, order=10)
    woh = h @ wo
    wi = 2 * woh[..., None] * h - wo
    lam = lambda v: ggx_lambda_f64(v, ax, ay)
    with np.errstate(divide="ignore", invalid="ignore"):
        g2 = 1.0 / ((1.0 + lam(wo[None, None, :])) * (1.0 + lam(wi)))  # separable Smith, as the BSDFs use
    live = (woh > 0) & (wi[..., 2] > 0)
    integrand = np.where(live, ggx_D_f64(h, ax, ay) * g2 * woh / wo[2], 0.0)
    return float(np.sum(integrand * w))


@pytest.mark.parametrize("ax,ay,theta", [(0.1, 0.1, 30.0), (0.5, 0.5, 60.0), (0.9, 0.9, 80.0), (0.2, 0.7, 50.0)])
def test_white_furnace_rough_conductor(prog, ax, ay, theta):
    p = params(ax=ax, ay=ay, c0=(1, 1, 1), c1=(1, 1, 1))  # F82 mode, F0 = 1: F = 1 at every angle
    wo = _wo(theta)
    _, _, weight, eta = prog.sample(COND_F82, p, wo, n=400_000)
    albedo = np.where(eta[:, None] >= 0, weight, 0.0).mean(0)
    ref = single_scattering_albedo_f64(np.radians(theta), ax, ay)
    assert ref < 1.0
    np.testing.assert_allclose(albedo, ref, atol=2.5e-3)
    # the same by quadrature of eval over the hemisphere of wi
    d, w = hemisphere_quadrature(n_theta_cells=80, n_phi=192)
    f, _ = prog.eval(COND_F82, p, wo, d)
    np.testing.assert_allclose((f[..., 0] * w).sum(), ref, rtol=3e-3)


def thin_reflectance_series_f64(cos_i, eta, terms=200):
    R = float(fresnel_f64(cos_i, eta))
    T = 1 - R
    return R + sum(T * T * R ** (2 * k + 1) for k in range(terms))  # R + T² R (1 + R² + R⁴ + ...)


@pytest.mark.parametrize("theta", [0.0, 45.0, 80.0, 100.0])
def test_thin_dielectric(prog, theta):
    eta, n = 1.5, 200_000
    wo = _wo(theta)
    p = params(eta=eta, c0=(0.9, 0.8, 0.7), c1=(0.6, 0.5, 0.4))
    wi, pdf, weight, ok = prog.sample(THIN, p, wo, n=n)
    assert np.all(ok >= 0)
    Rp = thin_reflectance_series_f64(abs(np.cos(np.radians(theta))), eta)
    refl = wi[:, 2] * wo[2] > 0
    pv = stats.binomtest(int(refl.sum()), n, Rp).pvalue
    assert pv > ALPHA, f"reflected {refl.mean():.4f}, R' = {Rp:.4f}"
    w = wo[:3].astype(np.float64)
    np.testing.assert_allclose(wi[refl], np.broadcast_to([-w[0], -w[1], w[2]], wi[refl].shape), atol=1e-6)
    np.testing.assert_allclose(wi[~refl], np.broadcast_to(-w, wi[~refl].shape), atol=1e-6)
    np.testing.assert_allclose(weight[refl], np.broadcast_to((0.9, 0.8, 0.7), weight[refl].shape), rtol=1e-6)
    np.testing.assert_allclose(weight[~refl], np.broadcast_to((0.6, 0.5, 0.4), weight[~refl].shape), rtol=1e-6)
    np.testing.assert_allclose(pdf[refl], Rp, rtol=1e-4)
    # the pane reflects more than one face and passes less than the straight sum 1 - R would
    assert Rp > fresnel_f64(abs(np.cos(np.radians(theta))), eta)
    # eval / pdf of a delta BSDF are zero for any pair: nothing to evaluate
    f, pd = prog.eval(THIN, p, wo, wi[:10])
    assert np.all(f == 0) and np.all(pd == 0)


def test_diffuse_fresnel_reflectance():
    # F_dr from outside at eta = 1.5 and from inside (Egan-Hilgeman / d'Eon's tables: 0.0918 and 0.5963)
    assert abs(diffuse_fresnel_reflectance(1.5) - 0.0918) < 1e-3
    assert abs(diffuse_fresnel_reflectance(1 / 1.5) - 0.5963) < 1e-3
    # reciprocity of the energy exchange: 1 - F_dr(1/η) = (1 - F_dr(η)) / η²
    for eta in (1.2, 1.5, 2.0):
        assert abs((1 - diffuse_fresnel_reflectance(1 / eta)) - (1 - diffuse_fresnel_reflectance(eta)) / eta**2) < 1e-9


def gltf_brdf_f64(base, metallic, roughness, wo, wi):
    """glTF 2.0 Appendix B (B.3.5's implementation), float64, in the specification's own terms (N = +z, V = wo, L = wi)."""
    base = np.asarray(base, float)
    a = roughness**2
    h = (wo + wi) / np.linalg.norm(wo + wi)
    nl, nv, nh, vh = wi[2], wo[2], h[2], abs(wo @ h)
    c_diff = base * (1 - metallic)
    f0 = 0.04 * (1 - metallic) + base * metallic
    F = f0 + (1 - f0) * (1 - vh) ** 5
    D = a**2 / (np.pi * (nh**2 * (a**2 - 1) + 1) ** 2)
    V = 1 / ((nl + np.sqrt(a**2 + (1 - a**2) * nl**2)) * (nv + np.sqrt(a**2 + (1 - a**2) * nv**2)))
    return (1 - F) * c_diff / np.pi + F * D * V


@pytest.mark.parametrize("metallic,roughness", [(0.0, 0.3), (1.0, 0.6), (0.4, 0.9)])
def test_gltf_is_the_specifications_brdf(prog, metallic, roughness):
    base = (0.9, 0.5, 0.2)
    p = params(c0=base, metallic=metallic, roughness=roughness)
    rng = np.random.default_rng(13)
    for wo, wi in zip(_random_dirs(rng, 40), _random_dirs(rng, 40), strict=False):
        f, _ = prog.eval(GLTF, p, np.array([*wo, 0], np.float32), wi[None])
        np.testing.assert_allclose(f[0], gltf_brdf_f64(base, metallic, roughness, wo, wi) * wi[2], rtol=1e-4, atol=1e-7)


def rough_dielectric_albedo_f64(theta_o, ax, ay, eta):
    """∫ D_wo(h) [F G1(w_r) + (1 - F) G1(w_t)] dh (separable Smith): the energy a rough dielectric keeps (reflected
    plus refracted, the refracted radiance's 1/η² undone), single scattering, float64, wo above the surface."""
    wo = np.array([np.sin(theta_o), 0.0, np.cos(theta_o)])
    h, w = hemisphere_quadrature(n_theta_cells=120, n_phi=256, order=10)
    lam = lambda v: ggx_lambda_f64(v, ax, ay)
    lam_o = lam(wo[None])[0]
    c = h @ wo
    vis = np.where(c > 0, ggx_D_f64(h, ax, ay) * c / (wo[2] * (1 + lam_o)), 0.0)
    F = fresnel_f64(np.clip(c, 1e-12, 1), eta)
    wr = 2 * c[..., None] * h - wo
    cos_t = np.sqrt(np.clip(1 - (1 - c**2) / eta**2, 0, None))
    wt = -wo / eta + (c / eta - cos_t)[..., None] * h
    with np.errstate(divide="ignore", invalid="ignore"):
        keep_r = np.where(wr[..., 2] > 0, 1.0 / (1 + lam(wr)), 0.0)  # G1(wo) G1(wi) / G1(wo)
        keep_t = np.where(wt[..., 2] < 0, 1.0 / (1 + lam(wt)), 0.0)
    return float(np.sum(vis * (F * keep_r + (1 - F) * keep_t) * w))


@pytest.mark.parametrize("ax,ay,theta", [(0.2, 0.2, 30.0), (0.6, 0.6, 70.0), (0.15, 0.5, 50.0)])
def test_rough_dielectric_energy_is_the_single_scattering_albedo(prog, ax, ay, theta):
    eta = 1.5
    wo = _wo(theta)
    _, _, weight, eta_s = prog.sample(DIELECTRIC, params(ax=ax, ay=ay, eta=eta), wo, n=400_000)
    ok = eta_s >= 0
    kept = np.where(ok, weight[:, 0] * np.where(ok, eta_s, 1.0) ** 2, 0.0).mean()  # refracted: × η² undoes 1/η²
    ref = rough_dielectric_albedo_f64(np.radians(theta), ax, ay, eta)
    assert ref < 1.0
    assert abs(kept - ref) < 2.5e-3, f"sampled albedo {kept:.5f}, numeric {ref:.5f}"


def test_f82_tint_fresnel(prog):
    """Hoffman 2023: F(1) = F0, F(0) = 1, the dip F(1/7) = tint × Schlick(1/7), and tint = 1 is Schlick."""
    f0, tint = np.array([0.9, 0.6, 0.3]), np.array([0.8, 0.9, 1.0])
    mu = np.array([1.0, 0.0, 1 / 7, 0.5, 0.05])
    got = prog.f82(params(c0=f0, c1=tint, c2=(1, 1, 1)), mu)
    schlick = f0[None, :] + (1 - f0[None, :]) * (1 - mu[:, None]) ** 5
    np.testing.assert_allclose(got[0], f0, rtol=1e-6)
    np.testing.assert_allclose(got[1], 1.0, rtol=1e-6)
    np.testing.assert_allclose(got[2], tint * schlick[2], rtol=1e-5)
    plain = prog.f82(params(c0=f0, c1=(1, 1, 1), c2=(0.5, 0.5, 0.5)), mu)
    np.testing.assert_allclose(plain, 0.5 * schlick, rtol=1e-5)  # c2 scales (specular_reflectance)
