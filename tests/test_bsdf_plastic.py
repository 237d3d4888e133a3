"""The smooth plastic BSDF (kernels/bsdfs/plastic.cl, Mitsuba 3's `plastic`), run on the device
through bsdf.cl's dispatch from the record worker/scene_compile.py writes.

- closed forms in float64: with rho = 0 only the coat's Fresnel reflection is left and the
  sampled throughput is F(cos θo) ks exactly; the hemisphere integral of eval (the diffuse
  lobe) is rho / (1 − F_dr,int [rho]) (1 − F(cos θo)) (1 − F_dr,ext) / η², both modes;
  the mean sample weight (the albedo) is that plus F ks;
- the specular sample is the mirror direction exactly, flagged delta, with the lobe's
  probability as its pdf and Mitsuba's weight ks F / p_s;
- chi-square of the diffuse lobe's samples against pdf(), and weight == eval / pdf per sample;
- one-sided: eval, pdf and sample are 0 from below;
- the path tracer (NEE + MIS on the diffuse lobe, the delta bounce at full weight): a plane
  facing the camera under a constant environment returns the closed-form albedo;
- a textured diffuse_reflectance (plastic and rough_plastic, both modes) renders as the same
  colour given as RGB.
"""

from __future__ import annotations

import numpy as np
import pytest

import kernels
from service.scene import validate_scene
from service.scene.materials import Plastic
from tests.chi2 import N_TESTS, SphericalDomain, chi2_test, corrected_alpha
from tests.scenes import camera, scene
from worker.fresnel_diffuse import diffuse_fresnel_reflectance
from worker.fresnel_diffuse import fresnel_dielectric as fresnel_f64
from worker.render import render_frame
from worker.scene_compile import material_record

KERNEL = r"""
#include "bsdfs/bsdf.cl"
#include "sampling/sobol_owen.cl"

__kernel void sample_k(__global const float4* mats, float4 wo, uint seed, int n, __global float4* out_wi,
                       __global float4* out_w) {
    int i = get_global_id(0);
    if (i >= n) return;
    Material m = material_load(mats, 0);
    Sampler s = sampler_start(seed, (uint)i, 0u, 1u);
    float u_lobe = sampler_next_1d(&s);
    float2 u = sampler_next_2d(&s);
    BsdfSample bs;
    int ok = bsdf_sample(&m, wo.xyz, u_lobe, u, 1.0f, &bs);
    out_wi[i] = ok ? (float4)(bs.wi, bs.pdf) : (float4)(0.0f);
    // w: 1 delta, 0 smooth, -1 no sample
    out_w[i] = ok ? (float4)(bs.weight, bs.delta ? 1.0f : 0.0f) : (float4)(0.0f, 0.0f, 0.0f, -1.0f);
}

__kernel void eval_k(__global const float4* mats, float4 wo, int n, __global const float4* wi, __global float4* out) {
    int i = get_global_id(0);
    if (i >= n) return;
    Material m = material_load(mats, 0);
    out[i] = (float4)(bsdf_eval(&m, wo.xyz, wi[i].xyz), bsdf_pdf(&m, wo.xyz, wi[i].xyz));
}
"""

N = 200_000
ALPHA = corrected_alpha(n_tests=N_TESTS + 3)


class Program:
    def __init__(self, device):
        import pyopencl as cl

        self.device = device
        program = device.program(kernels.source_from_text(KERNEL))
        self.sample_k = cl.Kernel(program, "sample_k")
        self.eval_k = cl.Kernel(program, "eval_k")

    def _buf(self, a):
        import pyopencl as cl

        return cl.Buffer(self.device.ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a, np.float32))

    def _run(self, kernel, n, *args):
        import pyopencl as cl
        import pyopencl.array as cla

        outs = [cla.empty(self.device.queue, n, cl.cltypes.float4) for _ in range(kernel.num_args - len(args))]
        kernel(self.device.queue, (self.device.global_size(n),), (self.device.local_size,), *args, *[o.data for o in outs])
        return [np.stack([g["x"], g["y"], g["z"], g["w"]], -1).astype(np.float64) for g in (o.get() for o in outs)]

    def sample(self, m: Plastic, wo, n=N, seed=7):
        wi, w = self._run(self.sample_k, n, self._buf(material_record(m)), wo, np.uint32(seed), np.int32(n))
        return wi[:, :3], wi[:, 3], w[:, :3], w[:, 3]  # wi, pdf, weight, kind (1 delta, 0 smooth, -1 none)

    def eval(self, m: Plastic, wo, dirs):
        flat = np.zeros((dirs.reshape(-1, 3).shape[0], 4), np.float32)
        flat[:, :3] = dirs.reshape(-1, 3)
        (o,) = self._run(self.eval_k, len(flat), self._buf(material_record(m)), wo, np.int32(len(flat)), self._buf(flat))
        return o[:, :3].reshape(dirs.shape[:-1] + (3,)), o[:, 3].reshape(dirs.shape[:-1])


@pytest.fixture(scope="module")
def prog(device):
    return Program(device)


def _wo(theta_deg, phi_deg=30.0):
    t, f = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(f), np.sin(t) * np.sin(f), np.cos(t), 0.0], np.float32)


def diffuse_albedo_f64(m: Plastic, cos_o: float) -> np.ndarray:
    """∫ eval dωi in closed form: the base's series, the two crossings of the coat, 1/η²."""
    eta = m.eta()
    rho = np.asarray(m.diffuse_reflectance, np.float64)
    fdr_int, fdr_ext = diffuse_fresnel_reflectance(1.0 / eta), diffuse_fresnel_reflectance(eta)
    base = rho / (1.0 - fdr_int * (rho if m.nonlinear else 1.0))
    # ∫ (1 - F(cos θi)) cos θi / π dωi = 1 - F_dr,ext: the coat's diffuse transmittance from outside
    return base * (1.0 - float(fresnel_f64(cos_o, eta))) * (1.0 - fdr_ext) / eta**2


def specular_f64(m: Plastic, cos_o: float) -> np.ndarray:
    return np.asarray(m.specular_reflectance, np.float64) * float(fresnel_f64(cos_o, m.eta()))


def hemisphere(n_theta=96, n_phi=64, order=6):
    """Gauss-Legendre nodes and weights of ∫ dω over the upper hemisphere in (cos θ, φ)."""
    x, w = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(0.0, 1.0, n_theta + 1)
    a, b = edges[:-1, None], edges[1:, None]
    mu, wmu = (0.5 * (b - a) * x + 0.5 * (b + a)).ravel(), (0.5 * (b - a) * w).ravel()
    phi = (np.arange(n_phi) + 0.5) * 2 * np.pi / n_phi
    M, P = np.meshgrid(mu, phi, indexing="ij")
    s = np.sqrt(1 - M**2)
    return np.stack([s * np.cos(P), s * np.sin(P), M], -1), wmu[:, None] * np.full(n_phi, 2 * np.pi / n_phi)


CASES = [
    ("linear", Plastic(diffuse_reflectance=(0.7, 0.3, 0.1))),
    ("nonlinear", Plastic(diffuse_reflectance=(0.7, 0.3, 0.1), nonlinear=True)),
    ("ior1.9-tinted", Plastic(diffuse_reflectance=(0.2, 0.5, 0.9), specular_reflectance=(0.9, 0.8, 0.5), int_ior=1.9)),
]


@pytest.mark.parametrize("theta", [0.0, 60.0, 85.0])
def test_black_base_reflects_only_the_coats_fresnel(prog, theta):
    m = Plastic(diffuse_reflectance=(0.0, 0.0, 0.0), specular_reflectance=(1.0, 0.5, 0.25))
    wo = _wo(theta)
    wi, pdf, weight, kind = prog.sample(m, wo, n=4096)
    assert np.all(kind == 1), "rho = 0: the specular sampling weight is 1, every sample the coat's reflection"
    np.testing.assert_allclose(weight, np.broadcast_to(specular_f64(m, np.cos(np.radians(theta))), weight.shape), rtol=2e-5)
    d, _ = hemisphere(8, 8, 2)
    f, _ = prog.eval(m, wo, d)
    assert np.all(f == 0.0)


@pytest.mark.parametrize("name,m", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("theta", [10.0, 50.0, 80.0])
def test_diffuse_lobe_and_albedo_closed_forms(prog, name, m, theta):
    wo = _wo(theta)
    cos_o = float(np.cos(np.radians(theta)))
    d, w = hemisphere()
    f, pdf = prog.eval(m, wo, d)
    np.testing.assert_allclose((f * w[..., None]).sum((0, 1)), diffuse_albedo_f64(m, cos_o), rtol=2e-4)
    _, _, weight, kind = prog.sample(m, wo)
    assert np.all(kind >= 0)
    albedo = weight.mean(0)
    np.testing.assert_allclose(albedo, diffuse_albedo_f64(m, cos_o) + specular_f64(m, cos_o), rtol=0.01, atol=1e-3)
    # the pdf's mass is the diffuse lobe's probability, the rest the delta lobe's
    np.testing.assert_allclose((pdf * w).sum(), 1.0 - (kind == 1).mean(), atol=5e-3)


@pytest.mark.parametrize("theta", [20.0, 75.0])
def test_specular_sample_is_the_exact_mirror_direction(prog, theta):
    m = CASES[2][1]
    wo = _wo(theta)
    wi, pdf, weight, kind = prog.sample(m, wo, n=20_000)
    spec = kind == 1
    assert 0.02 < spec.mean() < 0.98
    mirror = np.array([-wo[0], -wo[1], wo[2]], np.float64)
    assert np.all(wi[spec] == np.float32(mirror).astype(np.float64))
    # Mitsuba's lobe choice: p_s = F w_s / (F w_s + (1 - F)(1 - w_s)), w_s from the channel means
    F = float(fresnel_f64(np.cos(np.radians(theta)), m.eta()))
    ws = np.mean(m.specular_reflectance) / (np.mean(m.diffuse_reflectance) + np.mean(m.specular_reflectance))
    ps = F * ws / (F * ws + (1 - F) * (1 - ws))
    np.testing.assert_allclose(pdf[spec], ps, rtol=1e-4)
    np.testing.assert_allclose(spec.mean(), ps, atol=4 * np.sqrt(ps * (1 - ps) / len(kind)))
    want = specular_f64(m, np.cos(np.radians(theta))) / ps
    np.testing.assert_allclose(weight[spec], np.broadcast_to(want, weight[spec].shape), rtol=1e-4)


@pytest.mark.parametrize("name,m,theta", [("linear-t30", CASES[0][1], 30.0), ("tinted-t70", CASES[2][1], 70.0)])
def test_diffuse_sampling_chi2_and_weights(prog, name, m, theta):
    wo = _wo(theta)
    wi, pdf, weight, kind = prog.sample(m, wo)
    smooth = kind == 0
    domain = SphericalDomain(res=(20, 40))
    nodes, weights = domain.quadrature(order=6)
    expected = len(kind) * (prog.eval(m, wo, nodes)[1] * weights).sum(-1)
    result = chi2_test(domain.histogram(wi[smooth]), expected)
    assert result.p_value > ALPHA, f"{name}: {result}"
    f, pdf_eval = prog.eval(m, wo, wi[smooth][:20000])
    np.testing.assert_allclose(pdf[smooth][:20000], pdf_eval, rtol=1e-4)
    np.testing.assert_allclose(weight[smooth][:20000], f / pdf_eval[:, None], rtol=1e-4, atol=1e-6)


def test_one_sided_black_from_below(prog):
    m = CASES[0][1]
    d, _ = hemisphere(8, 8, 2)
    below = d * np.array([1.0, 1.0, -1.0])
    f, pdf = prog.eval(m, _wo(40.0), below)
    assert np.all(f == 0.0) and np.all(pdf == 0.0)
    wo_below = _wo(140.0)
    f, pdf = prog.eval(m, wo_below, d)
    assert np.all(f == 0.0) and np.all(pdf == 0.0)
    _, _, _, kind = prog.sample(m, wo_below, n=4096)
    assert np.all(kind == -1)


def _plane(material, env=0.8, spp=16, **kw):
    # a unit rectangle facing +z seen straight on through a narrow pinhole: every wo within 2° of the normal
    return validate_scene(
        scene(
            [{"type": "rectangle", "material": material}],
            lights=[{"type": "environment", "radiance": env}],
            cam=camera((0, 0, 6), (0, 0, 0), fov=8.0),
            width=16,
            height=16,
            spp=spp,
            **kw,
        )
    )


def test_path_tracer_returns_the_albedo_under_a_constant_environment():
    """NEE and MIS weigh the diffuse lobe, the delta bounce meets the environment at full weight."""
    spec = {"type": "plastic", "diffuse_reflectance": [0.7, 0.3, 0.1], "nonlinear": True, "int_ior": 1.6}
    image, _ = render_frame(_plane(spec, spp=64, max_depth=3))
    m = Plastic.model_validate(spec)
    expected = 0.8 * (diffuse_albedo_f64(m, 1.0) + specular_f64(m, 1.0))  # F varies by < 1e-4 within 2° of the normal
    got = image.rgba[..., :3].reshape(-1, 3).astype(np.float64)
    np.testing.assert_allclose(got.mean(0), expected, rtol=0.01)


TEXTURED = [
    ("plastic-linear", {"type": "plastic"}),
    ("plastic-nonlinear", {"type": "plastic", "nonlinear": True}),
    ("rough_plastic-linear", {"type": "rough_plastic", "alpha": 0.3}),
    ("rough_plastic-nonlinear", {"type": "rough_plastic", "alpha": 0.3, "nonlinear": True}),
]


@pytest.mark.parametrize("name,material", TEXTURED, ids=[t[0] for t in TEXTURED])
def test_a_textured_albedo_renders_as_the_same_rgb(name, material):
    """A 2×2 checkerboard of one colour is that colour: the per-texel mapping of the nonlinear term
    (and of rough_plastic's linear mode) equals the host's for an RGB albedo."""
    rho = [0.8, 0.45, 0.15]
    tex = {"type": "checkerboard", "color0": rho, "color1": rho}
    a, _ = render_frame(_plane({**material, "diffuse_reflectance": rho}, spp=4, max_depth=2))
    b, _ = render_frame(_plane({**material, "diffuse_reflectance": tex}, spp=4, max_depth=2))
    np.testing.assert_allclose(b.rgba, a.rgba, rtol=2e-5, atol=1e-6)
    assert a.rgba[..., 0].mean() > a.rgba[..., 2].mean() + 0.05  # the colour is there


@pytest.mark.parametrize("name,m", [CASES[1], CASES[2]], ids=["nonlinear", "ior1.9-tinted"])
def test_mitsubas_plastic_direction_by_direction(prog, name, m):
    """eval, pdf and the specular sample against Mitsuba 3's own plugin (skipped without mitsuba)."""
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    bsdf = mi.load_dict(
        {
            "type": "plastic",
            "int_ior": m.eta(),
            "ext_ior": 1.0,
            "nonlinear": m.nonlinear,
            "diffuse_reflectance": {"type": "rgb", "value": list(m.diffuse_reflectance)},
            "specular_reflectance": {"type": "rgb", "value": list(m.specular_reflectance)},
        }
    )
    ctx = mi.BSDFContext()
    rng = np.random.default_rng(5)
    wos, wis = rng.normal(size=(24, 3)), rng.normal(size=(24, 3))
    wos[:, 2], wis[:, 2] = np.abs(wos[:, 2]) + 0.05, np.abs(wis[:, 2]) + 0.05
    wos /= np.linalg.norm(wos, axis=1, keepdims=True)
    wis /= np.linalg.norm(wis, axis=1, keepdims=True)
    for wo, wi in zip(wos, wis, strict=True):
        si = mi.SurfaceInteraction3f()
        si.wi, si.n, si.sh_frame = mi.Vector3f(*wo), mi.Vector3f(0, 0, 1), mi.Frame3f(mi.Vector3f(0, 0, 1))
        wo4 = np.array([*wo, 0.0], np.float32)
        f, pdf = prog.eval(m, wo4, wi[None])
        # Mitsuba's F_dr is a fitted polynomial (~0.1 % off the integral ours is); the pdf has none
        np.testing.assert_allclose(f[0], np.array(bsdf.eval(ctx, si, mi.Vector3f(*wi))), rtol=3e-3, err_msg=f"wo={wo} wi={wi}")
        np.testing.assert_allclose(pdf[0], float(bsdf.pdf(ctx, si, mi.Vector3f(*wi))), rtol=1e-4)
        bs, value = bsdf.sample(ctx, si, 0.0, mi.Point2f(0.5, 0.5))  # sample1 = 0: the specular lobe
        wi_s, pdf_s, weight_s, kind = prog.sample(m, wo4, n=512)
        spec = kind == 1
        assert spec.any()
        np.testing.assert_allclose(wi_s[spec][0], np.array(bs.wo), atol=1e-6)
        np.testing.assert_allclose(pdf_s[spec][0], float(bs.pdf), rtol=1e-4)
        np.testing.assert_allclose(weight_s[spec][0], np.array(value), rtol=1e-4)
