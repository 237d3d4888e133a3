"""The rough plastic's coat tables (worker/rough_coat_transmittance.py) and the BSDF that uses them.

- the transmittance table t(μ) and the reflectance r(μ) the internal reflectance averages
  against an independent dense quadrature of their definitions: the rough dielectric's
  single-scattering transmittance / reflectance ∫ D_wi(m) (1 − F or F) G1(wo, m) dm over the
  visible-normal density D_wi(m) = G1(wi, m) (wi·m)⁺ D(m) / cos θi, with D, G1 and F written
  out here (Beckmann's G1 exact, where Mitsuba, and so the module, uses its rational fit),
  on a 320 × 320 midpoint grid of the distribution's own cos-weighted inverse CDF, not the
  module's visible-normal sampling or Gauss-Legendre grid;
- energy: r + t ≤ 1, and t → 1 − F as alpha → 0;
- the kernel's rough plastic with its table: its directional albedo (the mean sample weight)
  is r(μo) + t(μo) ρ / (1 − R_int) (2/η²) ∫ t μ dμ, the closed form of Mitsuba's model;
- against Mitsuba 3's roughplastic itself (skipped without mitsuba): the diffuse component's
  values (table and internal reflectance, linear and nonlinear, GGX and Beckmann) and the
  kernel's eval and pdf.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special

from tests.test_microfacet import PLASTIC, Program, _random_dirs, _wo, coat_params
from worker.rough_coat_transmittance import lerp_table, rough_coat, rough_reflectance, rough_transmittance

MUS = np.array([0.05, 0.2, 0.5, 0.8, 1.0])


def _fresnel(c, eta):
    s2 = (1 - c**2) / eta**2
    ct = np.sqrt(np.clip(1 - s2, 0, None))
    rs, rp = (c - eta * ct) / (c + eta * ct), (eta * c - ct) / (eta * c + ct)
    return np.where(s2 >= 1, 1.0, 0.5 * (rs**2 + rp**2))


def _G1(distribution, v, m, a):
    t2 = (v[..., 0] ** 2 + v[..., 1] ** 2) / v[..., 2] ** 2
    if distribution == "ggx":
        g = 2 / (1 + np.sqrt(1 + a * a * t2))
    else:  # Beckmann's exact Smith term
        with np.errstate(divide="ignore"):
            x = 1 / (a * np.sqrt(t2))
        lam = np.where(np.isinf(x), 0.0, 0.5 * (special.erf(x) - 1) + np.exp(-(x**2)) / (2 * x * np.sqrt(np.pi)))
        g = 1 / (1 + lam)
    return np.where(np.sum(v * m, -1) * v[..., 2] > 0, g, 0.0)


def brute_force(distribution, mu, alpha, eta, transmit, n=320):
    """∫ D_wi(m) X(m) G1(wo, m) dm by the midpoint rule in (s, φ), m from the cos-weighted inverse CDF of D at
    U = 1 - (1 - s)³ (dU = 3 (1 - s)² ds: the grazing normals of the tail, where U → 1, get their share)."""
    u = (np.arange(n) + 0.5) / n
    S, P = np.meshgrid(u, 2 * np.pi * u, indexing="ij")
    U, dU = 1 - (1 - S) ** 3, 3 * (1 - S) ** 2
    tan2 = alpha**2 * U / (1 - U) if distribution == "ggx" else -(alpha**2) * np.log(1 - U)
    ct = 1 / np.sqrt(1 + tan2)
    st = np.sqrt(1 - ct**2)
    m = np.stack([st * np.cos(P), st * np.sin(P), ct], -1)
    wi = np.array([np.sqrt(1 - mu**2), 0.0, mu])
    c = m @ wi
    # D cos θm dm is the uniform measure dU dφ / (2π): D_wi dm = G1(wi) c⁺ / (μ cos θm) dU dφ / (2π)
    weight = _G1(distribution, np.broadcast_to(wi, m.shape), m, alpha) * np.clip(c, 0, None) / (mu * ct)
    F = _fresnel(np.clip(c, 1e-12, 1), eta)
    if transmit:
        eta_ti = 1 / eta
        cos_t = np.sqrt(np.clip(1 - (1 - c**2) * eta_ti**2, 0, None))
        wo = m * (c * eta_ti - cos_t)[..., None] - wi * eta_ti
        g = np.where(wo[..., 2] < 0, _G1(distribution, wo, m, alpha), 0.0) * (1 - F)
    else:
        wo = 2 * c[..., None] * m - wi
        g = np.where(wo[..., 2] > 0, _G1(distribution, wo, m, alpha), 0.0) * F
    return float(np.mean(weight * g * dU))


@pytest.mark.parametrize("distribution,alpha,eta", [("ggx", 0.1, 1.5), ("ggx", 0.5, 1.7), ("beckmann", 0.3, 1.33)])
def test_tables_are_the_rough_interfaces_integrals(distribution, alpha, eta):
    t = rough_transmittance(distribution, MUS, alpha, eta)
    r_in = rough_reflectance(distribution, MUS, alpha, 1 / eta)  # seen from inside: what R_int averages
    r_out = rough_reflectance(distribution, MUS, alpha, eta)
    tol = 1e-3 if distribution == "ggx" else 5e-3  # Beckmann: Mitsuba's rational G1 (< 0.35 %) against the exact one
    # from inside, Mitsuba's 128 x 128 grid itself is 1.2e-3 off at the kink total internal reflection puts in F
    # (GGX 0.5, 1/1.7, μ = 1: 0.11153 where 512 x 512 nodes give 0.11277 and this brute force 0.11289)
    tol_in = tol + 1e-3
    for k, mu in enumerate(MUS):
        assert t[k] == pytest.approx(brute_force(distribution, mu, alpha, eta, True), abs=tol), f"t({mu})"
        assert r_in[k] == pytest.approx(brute_force(distribution, mu, alpha, 1 / eta, False), abs=tol_in), f"r_int({mu})"
        assert r_out[k] == pytest.approx(brute_force(distribution, mu, alpha, eta, False), abs=tol), f"r({mu})"
    assert np.all(t + r_out <= 1 + 1e-6) and np.all(t + r_out > 0.5)  # masking only loses light
    coat = rough_coat(distribution, alpha, eta)
    mu = np.maximum(1e-6, np.linspace(0, 1, 64))
    assert coat.internal_reflectance == pytest.approx(2 * np.mean(rough_reflectance(distribution, mu, alpha, 1 / eta) * mu))
    assert rough_coat(distribution, alpha, eta) is coat  # cached


def test_a_smooth_coat_transmits_one_minus_fresnel():
    coat = rough_coat("ggx", 1e-3, 1.5)
    mu = np.linspace(0.2, 1.0, 30)
    np.testing.assert_allclose(lerp_table(coat.table, mu), 1 - _fresnel(mu, 1.5), atol=3e-3)


@pytest.fixture(scope="module")
def prog(device):
    return Program(device)


@pytest.mark.parametrize("alpha,theta", [(0.1, 20.0), (0.5, 65.0)])
def test_kernel_albedo_is_mitsubas_model(prog, alpha, theta):
    eta, rho = 1.5, np.array([0.9, 0.5, 0.2])
    coat = rough_coat("ggx", alpha, eta)
    wo = _wo(theta)
    _, _, weight, ok = prog.sample(PLASTIC, coat_params(ax=alpha, eta=eta, c0=tuple(rho)), wo)
    albedo = np.where(ok[:, None] >= 0, weight, 0.0).mean(0)
    mu_o = float(wo[2])
    x = (np.arange(20000) + 0.5) / 20000
    escape = 2 * np.mean(lerp_table(coat.table, x) * x) / eta**2  # (2/η²) ∫ t μ dμ of the piecewise-linear table
    diffuse = float(lerp_table(coat.table, np.array([mu_o]))[0]) * rho / (1 - coat.internal_reflectance * rho) * escape
    expect = brute_force("ggx", mu_o, alpha, eta, False) + diffuse
    np.testing.assert_allclose(albedo, expect, atol=4e-3)
    assert np.all(albedo < 1)


# -- against Mitsuba 3 ---------------------------------------------------------------------------
def _mitsuba():
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    return mi


def _mi_eval(mi, bsdf, wo, wi, component=None):
    si = mi.SurfaceInteraction3f()
    si.wi = mi.Vector3f(*wo)
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    ctx = mi.BSDFContext()
    if component is not None:
        ctx.component = component
    return np.array(bsdf.eval(ctx, si, mi.Vector3f(*wi)), np.float64), float(bsdf.pdf(ctx, si, mi.Vector3f(*wi)))


@pytest.mark.parametrize("distribution", ["ggx", "beckmann"])
@pytest.mark.parametrize("nonlinear", [False, True])
def test_diffuse_term_is_mitsubas(distribution, nonlinear):
    mi = _mitsuba()
    alpha, eta, rho = 0.25, 1.6, np.array([0.8, 0.4, 0.1])
    bsdf = mi.load_dict(
        {
            "type": "roughplastic",
            "distribution": distribution,
            "alpha": alpha,
            "int_ior": eta,
            "ext_ior": 1.0,
            "nonlinear": nonlinear,
            "diffuse_reflectance": {"type": "rgb", "value": rho.tolist()},
        }
    )
    coat = rough_coat(distribution, alpha, eta)
    R = coat.internal_reflectance
    base = rho / (1 - R * rho) if nonlinear else rho / (1 - R)
    rng = np.random.default_rng(4)
    for wo, wi in zip(_random_dirs(rng, 40), _random_dirs(rng, 40), strict=False):
        t = lerp_table(coat.table, np.array([wo[2], wi[2]]))
        ours = base * t[0] * t[1] * wi[2] / (np.pi * eta**2)
        theirs, _ = _mi_eval(mi, bsdf, wo, wi, component=1)  # the diffuse lobe only
        np.testing.assert_allclose(ours, theirs, rtol=2e-5)


@pytest.mark.parametrize("nonlinear,rho", [(True, (0.5, 0.5, 0.5)), (False, (0.7, 0.3, 0.1))])
def test_kernel_is_mitsubas_roughplastic(prog, nonlinear, rho):
    mi = _mitsuba()
    alpha, eta = 0.3, 1.5
    plugin = {"type": "roughplastic", "distribution": "ggx", "alpha": alpha, "int_ior": eta, "ext_ior": 1.0, "nonlinear": nonlinear}
    bsdf = mi.load_dict({**plugin, "diffuse_reflectance": {"type": "rgb", "value": list(rho)}})
    R = rough_coat("ggx", alpha, eta).internal_reflectance
    r = np.asarray(rho)
    series = r if nonlinear else r / (1 - R + R * r)  # the albedo the kernel's series takes (worker/scene_compile.py)
    p = coat_params(ax=alpha, eta=eta, c0=tuple(series))
    rng = np.random.default_rng(5)
    for wo, wi in zip(_random_dirs(rng, 60), _random_dirs(rng, 60), strict=False):
        f, pdf = prog.eval(PLASTIC, p, np.array([*wo, 0.0], np.float32), wi[None])
        fm, pm = _mi_eval(mi, bsdf, wo, wi)
        np.testing.assert_allclose(f[0], fm, rtol=3e-4, atol=1e-7, err_msg=f"wo={wo} wi={wi}")
        if nonlinear:  # a grey albedo: Mitsuba's specular sampling weight (channel means) is ours (luminances)
            np.testing.assert_allclose(pdf[0], pm, rtol=3e-4, atol=1e-7, err_msg=f"pdf wo={wo} wi={wi}")
