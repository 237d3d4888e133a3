"""The Beckmann microfacet distribution (kernels/bsdfs/microfacet.cl, core/erf.cl) and the rough BSDFs with it, on the device.

Against closed forms in float64 (always):
- core/erf.cl's float32 erf and erfinv against scipy;
- D equals the tan θ form of Walter et al. 2007 and is normalised over projected area (quadrature);
  G1 is Mitsuba's rational approximation exactly and the exact erf form within that approximation's
  0.35 %; the visible-normal pdf integrates to G1_approx(wo) / G1_exact(wo) (what the approximation
  leaves of 1);
- chi-square (Šidák-corrected, tests/chi2.py) of the visible normals against the exact visible-normal
  density (exact G1), and of each rough BSDF's sample() with Beckmann against its pdf();
- energy: a rough conductor with F = 1 and a rough dielectric keep, by sampling, the single-scattering
  albedo computed here in float64 (the exact visible-normal density times the BSDF's separable G1s).
Against Mitsuba 3's own python (when mitsuba is importable; the CI test extra does not install it):
``mi.MicrofacetDistribution``'s eval, smith_g1, pdf and sample (the same normal for the same u), and
the roughconductor and roughdielectric plugins' eval and pdf.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special

from tests.chi2 import N_TESTS, SphericalDomain, chi2_test, corrected_alpha
from tests.test_microfacet import COND_F82, COND_IOR, DIELECTRIC, GOLD, PLASTIC, Program, _wo, hemisphere_quadrature, params
from worker.fresnel_diffuse import diffuse_fresnel_reflectance
from worker.fresnel_diffuse import fresnel_dielectric as fresnel_f64

N = 400_000  # per chi-square test: fewer than test_microfacet's 1M, for the suite's time
N_CHI2_HERE = 10
ALPHA = corrected_alpha(n_tests=N_TESTS + N_CHI2_HERE)


@pytest.fixture(scope="module")
def prog(device):
    return Program(device)


# ---- float64 references (tan θ forms, written independently of the kernel) ----


def _tan_and_alpha(w, ax, ay):
    """tan θ of w and the roughness projected on w's azimuth, sqrt(cos²φ ax² + sin²φ ay²)."""
    cos = np.abs(w[..., 2])
    phi = np.arctan2(w[..., 1], w[..., 0])
    tan = np.sqrt(np.clip(1 - cos**2, 0, None)) / np.maximum(cos, 1e-300)
    return tan, np.sqrt(np.cos(phi) ** 2 * ax**2 + np.sin(phi) ** 2 * ay**2)


def beckmann_D_f64(h, ax, ay):
    cos = h[..., 2]
    phi = np.arctan2(h[..., 1], h[..., 0])
    c = np.maximum(cos, 1e-100)  # below the surface D is 0 anyway
    e = np.clip(1 - cos**2, 0, None) / c**2 * (np.cos(phi) ** 2 / ax**2 + np.sin(phi) ** 2 / ay**2)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):  # grazing: exp(-e) = 0 over c^4 -> 0
        d = np.exp(-e) / (np.pi * ax * ay * c**4)
    return np.where((cos > 0) & np.isfinite(d), d, 0.0)


def beckmann_G1_exact_f64(w, ax, ay):
    """1 / (1 + Λ(a)), Λ(a) = (erf(a) - 1) / 2 + exp(-a²) / (2 a √π), a = 1 / (α tan θ)."""
    tan, alpha = _tan_and_alpha(w, ax, ay)
    with np.errstate(divide="ignore"):
        a = 1.0 / (alpha * tan)
    lam = np.where(np.isfinite(a), (special.erf(a) - 1) / 2 + np.exp(-(a**2)) / (2 * a * np.sqrt(np.pi)), 0.0)
    return 1.0 / (1.0 + lam)


def beckmann_G1_rational_f64(w, ax, ay):
    """Walter et al. 2007 eq. 27 (Mitsuba 3's smith_g1 for Beckmann)."""
    tan, alpha = _tan_and_alpha(w, ax, ay)
    with np.errstate(divide="ignore"):
        a = 1.0 / (alpha * tan)
    g = (3.535 * a + 2.181 * a**2) / (1 + 2.276 * a + 2.577 * a**2)
    return np.where(a >= 1.6, 1.0, g)


def beckmann_visible_f64(wo, h, ax, ay):
    """The exact visible-normal density G1(wo) max(0, wo·h) D(h) / wo.z (exact G1)."""
    woh = h @ wo
    return np.where(woh > 0, beckmann_G1_exact_f64(wo[None], ax, ay)[0] * woh * beckmann_D_f64(h, ax, ay) / wo[2], 0.0)


ROUGH = [(0.05, 0.05), (0.2, 0.2), (0.5, 0.5), (0.9, 0.9), (0.1, 0.4), (0.6, 0.15)]


def test_erf_and_erfinv_float32(prog):
    x = np.linspace(-4, 4, 4001)
    erf, _ = prog.erf(x)
    assert np.max(np.abs(erf - special.erf(x.astype(np.float32)))) < 6e-7  # A&S 7.1.26: 1.5e-7; with float32 rounding 4.5e-7 measured
    y = np.concatenate([np.linspace(-0.9999, 0.9999, 4001), [-0.99999994, 0.99999994, -1.0, 1.0]]).astype(np.float32)
    _, inv = prog.erf(y)
    assert np.all(np.isfinite(inv))
    ref = special.erfinv(np.clip(y.astype(np.float64), -0.99999994, 0.99999994))
    rel = np.abs(inv - ref) / np.maximum(np.abs(ref), 1e-30)
    body = (np.abs(y) > 1e-6) & (np.abs(y) <= 0.99999)
    assert rel[body].max() < 1e-6, rel[body].max()  # 2.4e-7 measured
    assert rel[~body & (np.abs(y) > 1e-6)].max() < 1e-3  # at +-1: held at erfinv(1 - 2^-24), finite
    assert np.all(np.diff(inv[:4001]) > 0)  # monotonic: the Newton iteration relies on it


@pytest.mark.parametrize("ax,ay", ROUGH)
def test_beckmann_terms_match_float64_and_normalise(prog, ax, ay):
    wo = _wo(50.0, 30.0)
    d, w = hemisphere_quadrature(n_theta_cells=80)
    t = prog.beckmann_terms(wo, ax, ay, d)
    D, vis, g1, dispatched = t[..., 0], t[..., 1], t[..., 2], t[..., 3]
    ref_D = beckmann_D_f64(d, ax, ay)
    live = ref_D * d[..., 2] > 1e-12
    np.testing.assert_allclose(D[live], ref_D[live], rtol=5e-5)
    np.testing.assert_array_equal(dispatched, D)  # microfacet_D with the switch on is beckmann_D
    # ∫ D(h) cos θh dh = 1 (projected area)
    assert abs(np.sum(D * d[..., 2] * w) - 1.0) < 1e-3
    # G1: Mitsuba's rational form exactly, the exact erf form within its 0.35 %
    mid = d[..., 2] > 1e-3
    np.testing.assert_allclose(g1[mid], beckmann_G1_rational_f64(d[mid], ax, ay), rtol=2e-5)
    exact = beckmann_G1_exact_f64(d[mid], ax, ay)
    assert np.max(np.abs(g1[mid] / exact - 1)) < 3.6e-3
    # the visible-normal pdf integrates to what the approximate G1(wo) makes of 1
    wo64 = wo[:3].astype(np.float64)
    ratio = beckmann_G1_rational_f64(wo64[None], ax, ay)[0] / beckmann_G1_exact_f64(wo64[None], ax, ay)[0]
    assert abs(np.sum(vis * w) - ratio) < 1e-3


VNDF = [(0.05, 30.0), (0.2, 70.0), (0.6, 10.0), (0.9, 85.0), ((0.6, 0.15), 70.0)]


@pytest.mark.parametrize("alpha,theta", VNDF, ids=[f"a{a}-t{t:g}" for a, t in VNDF])
def test_visible_normal_sampling_chi2(prog, alpha, theta):
    """The sampler draws the exact visible-normal density (exact G1), not the pdf the approximate G1 gives."""
    ax, ay = alpha if isinstance(alpha, tuple) else (alpha, alpha)
    wo = _wo(theta, 20.0)
    h, pdf = prog.vndf(wo, ax, ay, n=N, beckmann=True)
    assert np.all(np.isfinite(h)) and np.all(h[:, 2] > 0)
    np.testing.assert_allclose(np.linalg.norm(h, axis=1), 1.0, atol=1e-5)
    domain = SphericalDomain(res=(40, 80))
    nodes, weights = domain.quadrature(order=16)
    expected = len(h) * (beckmann_visible_f64(wo[:3].astype(np.float64), nodes, ax, ay) * weights).sum(-1)
    result = chi2_test(domain.histogram(h), expected)
    assert result.p_value > ALPHA, f"Beckmann VNDF ax={ax} ay={ay} theta={theta}: {result}"
    np.testing.assert_allclose(pdf[:20000], prog.beckmann_terms(wo, ax, ay, h[:20000])[..., 1], rtol=1e-4)


GOLD_P = dict(c0=GOLD[0], c1=GOLD[1], c2=(1, 1, 1), beckmann=True)
BSDFS = [
    ("conductor-a0.2-t30", COND_IOR, params(ax=0.2, **GOLD_P), 30.0),
    ("conductor-aniso-0.1x0.5-t60", COND_IOR, params(ax=0.1, ay=0.5, **GOLD_P), 60.0),
    ("dielectric-a0.3-t45", DIELECTRIC, params(ax=0.3, eta=1.5, beckmann=True), 45.0),
    ("dielectric-inside-a0.5-t30", DIELECTRIC, params(ax=0.5, eta=1.5, beckmann=True), 150.0),
    (
        "plastic-a0.3-t60",
        PLASTIC,
        params(ax=0.3, eta=1.5, fdr=diffuse_fresnel_reflectance(1 / 1.5), c0=(0.7, 0.3, 0.1), beckmann=True),
        60.0,
    ),
]


@pytest.mark.parametrize("name,kind,p,theta", BSDFS, ids=[b[0] for b in BSDFS])
def test_bsdf_sampling_chi2(prog, name, kind, p, theta):
    wo = _wo(theta, 35.0)
    wi, pdf, weight, eta = prog.sample(kind, p, wo, n=N)
    ok = eta >= 0
    assert ok.mean() > 0.5, f"{name}: only {ok.mean():.3f} of samples succeeded"
    domain = SphericalDomain(res=(40, 80))
    nodes, weights = domain.quadrature(order=16)
    pdf_nodes = prog.eval(kind, p, wo, nodes)[1]
    result = chi2_test(domain.histogram(wi[ok]), len(wi) * (pdf_nodes * weights).sum(-1))
    assert result.p_value > ALPHA, f"{name}: {result}"
    f, pdf_eval = prog.eval(kind, p, wo, wi[ok][:20000])
    np.testing.assert_allclose(pdf[ok][:20000], pdf_eval, rtol=2e-3, atol=1e-6)
    np.testing.assert_allclose(weight[ok][:20000], f / pdf_eval[:, None], rtol=2e-3, atol=1e-5)
    # the GGX switch really is off: the same record as GGX gives another density
    ggx = p.copy()
    ggx[15] = 0.0
    assert np.abs(prog.eval(kind, ggx, wo, nodes)[1] - pdf_nodes).max() > 0.05 * pdf_nodes.max()


def _albedo_f64(theta_o, ax, ay, eta=None):
    """Single scattering by sampling's measure: ∫ D_vis,exact(h) [F G1(w_r) + (1 - F) G1(w_t)] dh with the BSDF's
    rational G1 (eta None: a conductor with F = 1), float64; the refracted radiance's 1/η² left out."""
    wo = np.array([np.sin(theta_o), 0.0, np.cos(theta_o)])
    h, w = hemisphere_quadrature(n_theta_cells=120, n_phi=256, order=10)
    c = h @ wo
    vis = beckmann_visible_f64(wo, h, ax, ay)
    wr = 2 * c[..., None] * h - wo
    keep_r = np.where(wr[..., 2] > 0, beckmann_G1_rational_f64(wr, ax, ay), 0.0)
    if eta is None:
        return float(np.sum(vis * keep_r * w))
    F = fresnel_f64(np.clip(c, 1e-12, 1), eta)
    cos_t = np.sqrt(np.clip(1 - (1 - c**2) / eta**2, 0, None))
    wt = -wo / eta + (c / eta - cos_t)[..., None] * h
    keep_t = np.where(wt[..., 2] < 0, beckmann_G1_rational_f64(wt, ax, ay), 0.0)
    return float(np.sum(vis * (F * keep_r + (1 - F) * keep_t) * w))


@pytest.mark.parametrize("ax,ay,theta", [(0.1, 0.1, 30.0), (0.5, 0.5, 60.0), (0.9, 0.9, 80.0), (0.2, 0.7, 50.0)])
def test_white_furnace_rough_conductor(prog, ax, ay, theta):
    p = params(ax=ax, ay=ay, c0=(1, 1, 1), c1=(1, 1, 1), beckmann=True)  # F82 mode, F0 = 1: F = 1
    wo = _wo(theta)
    _, _, weight, eta = prog.sample(COND_F82, p, wo, n=400_000)
    albedo = np.where(eta[:, None] >= 0, weight, 0.0).mean(0)
    ref = _albedo_f64(np.radians(theta), ax, ay)
    assert ref < 1.0
    np.testing.assert_allclose(albedo, ref, atol=2.5e-3)
    # eval integrates to the same up to the pdf's G1_approx / G1_exact (the sampler's density is the exact one)
    d, w = hemisphere_quadrature(n_theta_cells=80, n_phi=192)
    f, _ = prog.eval(COND_F82, p, wo, d)
    wo64 = wo[:3].astype(np.float64)[None]
    ratio = beckmann_G1_rational_f64(wo64, ax, ay)[0] / beckmann_G1_exact_f64(wo64, ax, ay)[0]
    np.testing.assert_allclose((f[..., 0] * w).sum(), ref * ratio, rtol=3e-3)


@pytest.mark.parametrize("ax,ay,theta", [(0.2, 0.2, 30.0), (0.6, 0.6, 70.0), (0.15, 0.5, 50.0)])
def test_rough_dielectric_energy_is_the_single_scattering_albedo(prog, ax, ay, theta):
    eta = 1.5
    wo = _wo(theta)
    _, _, weight, eta_s = prog.sample(DIELECTRIC, params(ax=ax, ay=ay, eta=eta, beckmann=True), wo, n=400_000)
    ok = eta_s >= 0
    kept = np.where(ok, weight[:, 0] * np.where(ok, eta_s, 1.0) ** 2, 0.0).mean()  # refracted: × η² undoes 1/η²
    ref = _albedo_f64(np.radians(theta), ax, ay, eta)
    assert ref < 1.0
    assert abs(kept - ref) < 2.5e-3, f"sampled albedo {kept:.5f}, numeric {ref:.5f}"


def test_the_distribution_field_is_validated_and_reaches_the_record():
    from service.scene import SceneError, validate_scene
    from tests.test_surface_maps import floor_scene, sun
    from worker.scene_compile import MAT_FLAG_BECKMANN, MAT_FLAG_TWO_SIDED, material_record

    def material(m):
        return validate_scene(floor_scene(m, [sun(0.0)])).shapes[0].material

    for kind in ({"type": "rough_conductor"}, {"type": "rough_dielectric"}, {"type": "rough_plastic"}):
        beck = int(material_record(material({**kind, "distribution": "beckmann", "alpha": 0.2}))[0, 1])
        ggx = int(material_record(material({**kind, "alpha": 0.2}))[0, 1])
        assert beck & MAT_FLAG_BECKMANN and not ggx & MAT_FLAG_BECKMANN and beck & ~MAT_FLAG_BECKMANN == ggx, kind
    wrapped = {"type": "two_sided", "bsdf": {"type": "rough_plastic", "distribution": "beckmann", "roughness": 0.4}}
    both = MAT_FLAG_BECKMANN | MAT_FLAG_TWO_SIDED
    assert int(material_record(material(wrapped))[0, 1]) & both == both
    # the programs: a scene with no Beckmann material builds the switch away (-DMICROFACET_GGX_ONLY), one with it not
    from worker.device import default_device
    from worker.scene_compile import compile_scene
    from worker.scene_device import SceneBuffers

    for dist, ggx_only in (("ggx", True), ("beckmann", False)):
        cs = compile_scene(validate_scene(floor_scene({"type": "rough_conductor", "alpha": 0.2, "distribution": dist}, [sun(0.0)])))
        assert cs.has_beckmann is not ggx_only
        assert ("-DMICROFACET_GGX_ONLY" in SceneBuffers(default_device(), cs).kernel_args.build_options) is ggx_only
    for bad in ({"type": "rough_conductor", "distribution": "phong"}, {"type": "gltf_pbr", "distribution": "beckmann"}):
        with pytest.raises(SceneError) as e:
            material(bad)
        assert "distribution" in str(e.value) and "shapes[0].material" in str(e.value), str(e.value)


@pytest.mark.parametrize("distribution", ["ggx", "beckmann"])
def test_the_path_tracer_renders_the_closed_form_highlight(distribution):
    """A floor with F = 1 seen straight down under a sun 20 deg off toward +u: every pixel is
    E f cos θi = E D(h) G1(wi) / 4 (G1(wo) = 1 along the normal), anisotropic, evaluated in float64 here:
    the material's flag reaches the path tracer's BSDF and picks the distribution."""
    from tests.test_microfacet import ggx_D_f64, ggx_lambda_f64
    from tests.test_surface_maps import floor_scene, render, sun

    ax, ay, theta, E = 0.3, 0.15, np.radians(20.0), 2.0
    mat = {"type": "rough_conductor", "base_color": [1, 1, 1], "alpha_u": ax, "alpha_v": ay, "distribution": distribution}
    img = render(floor_scene(mat, [sun(20.0)], width=8, spp=1))[..., :3]
    wi = np.array([-np.sin(theta), 0.0, np.cos(theta)])  # toward the sun in the floor's (u, v, n) frame
    h = (wi + [0, 0, 1]) / np.linalg.norm(wi + [0, 0, 1])
    if distribution == "beckmann":
        want = E * beckmann_D_f64(h[None], ax, ay)[0] * beckmann_G1_rational_f64(wi[None], ax, ay)[0] / 4
    else:
        want = E * ggx_D_f64(h[None], ax, ay)[0] / (1 + ggx_lambda_f64(wi[None], ax, ay)[0]) / 4
    np.testing.assert_allclose(img, want, rtol=2e-4)


# ---- Mitsuba 3's own implementation ----


@pytest.fixture(scope="module")
def mi():
    mitsuba = pytest.importorskip("mitsuba")
    mitsuba.set_variant("scalar_rgb")
    return mitsuba


def _dirs(rng, n, lower=False):
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:, 2] = np.abs(v[:, 2]) * (-1 if lower else 1)
    return v[np.abs(v[:, 2]) > 0.05]


@pytest.mark.parametrize("ax,ay", [(0.15, 0.15), (0.5, 0.5), (0.1, 0.45)])
def test_distribution_matches_mitsuba(prog, mi, ax, ay):
    distr = mi.MicrofacetDistribution(mi.MicrofacetType.Beckmann, ax, ay)
    rng = np.random.default_rng(31)
    for wo in _dirs(rng, 6):
        wo4 = np.array([*wo, 0.0], np.float32)
        hs = _dirs(rng, 300)
        t = prog.beckmann_terms(wo4, ax, ay, hs)
        mv = lambda v: mi.Vector3f(*map(float, v))
        D = np.array([distr.eval(mv(h)) for h in hs])
        g1 = np.array([distr.smith_g1(mv(h), mi.Vector3f(0, 0, 1)) for h in hs])
        pdf = np.array([distr.pdf(mv(wo), mv(h)) for h in hs])
        live = D > 1e-6 * D.max()
        np.testing.assert_allclose(t[live, 0], D[live], rtol=1e-4)
        np.testing.assert_allclose(t[..., 2], g1, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(t[live, 1], pdf[live], rtol=1e-4, atol=1e-6)
        # the same normal for the same sample (Newton in the erf domain, in float32 both)
        us = rng.random((200, 2))
        ours, our_pdf = prog.vndf_at(wo4, ax, ay, us)
        theirs = [distr.sample(mv(wo), mi.Point2f(*map(float, u))) for u in us]
        np.testing.assert_allclose(ours, np.array([np.array(m) for m, _ in theirs]), atol=2e-4)
        np.testing.assert_allclose(our_pdf, np.array([p for _, p in theirs]), rtol=2e-3)


def _mitsuba_bsdf_eval(mi, bsdf, wo, wis):
    si = mi.SurfaceInteraction3f()
    si.wi = mi.Vector3f(*map(float, wo))
    ctx = mi.BSDFContext()
    f = np.array([np.array(bsdf.eval(ctx, si, mi.Vector3f(*map(float, wi)))) for wi in wis])
    pdf = np.array([bsdf.pdf(ctx, si, mi.Vector3f(*map(float, wi))) for wi in wis])
    return f, pdf


@pytest.mark.parametrize("kind", ["roughconductor", "roughdielectric"])
def test_bsdfs_match_mitsuba(prog, mi, kind):
    ax, ay = 0.3, 0.12
    if kind == "roughconductor":
        plugin = {"type": kind, "material": "none", "distribution": "beckmann", "alpha_u": ax, "alpha_v": ay}
        ours_kind, p = COND_F82, params(ax=ax, ay=ay, c0=(1, 1, 1), c1=(1, 1, 1), beckmann=True)  # F = 1, as material none
    else:
        plugin = {"type": kind, "int_ior": 1.5, "ext_ior": 1.0, "distribution": "beckmann", "alpha_u": ax, "alpha_v": ay}
        ours_kind, p = DIELECTRIC, params(ax=ax, ay=ay, eta=1.5, beckmann=True)
    bsdf = mi.load_dict(plugin)
    rng = np.random.default_rng(32)
    wos = _dirs(rng, 4) if kind == "roughconductor" else np.concatenate([_dirs(rng, 3), _dirs(rng, 3, lower=True)])
    for wo in wos:
        wis = np.concatenate([_dirs(rng, 150), _dirs(rng, 150, lower=True)])
        f, pdf = prog.eval(ours_kind, p, np.array([*wo, 0.0], np.float32), wis)
        mf, mpdf = _mitsuba_bsdf_eval(mi, bsdf, wo, wis)
        scale = mf.max() + 1e-6
        np.testing.assert_allclose(f, mf, rtol=2e-3, atol=2e-5 * scale, err_msg=f"{kind} wo={wo}")
        np.testing.assert_allclose(pdf, mpdf, rtol=2e-3, atol=2e-5 * (mpdf.max() + 1e-6), err_msg=f"{kind} wo={wo}")
