"""The new BSDFs against Mitsuba 3's own plugins, evaluated by Mitsuba (skipped where mitsuba is not importable).

Mitsuba's microfacet plugins use the separable Smith term G1(wo) G1(wi), and so
do ours (kernels/bsdfs/bsdf.cl): everything — D, G, the anisotropy axes, the
Fresnel terms, Walter's Jacobians and the radiance scaling of refraction — must
agree exactly, and so must the pdfs (both sample visible normals). The rough plastic's diffuse term is compared with
Mitsuba's ``plastic`` with nonlinear = true at a coat roughness of 0.001 and away from
the mirror direction (where the specular lobe is nil); the thin dielectric's
reflection probability with ``thindielectric``'s.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.test_microfacet import COND_IOR, DIELECTRIC, PLASTIC, THIN, Program, _random_dirs, params
from worker.fresnel_diffuse import diffuse_fresnel_reflectance

mi = pytest.importorskip("mitsuba")


@pytest.fixture(scope="module")
def prog(device):
    mi.set_variant("scalar_rgb")
    return Program(device)


def _si(wo):
    si = mi.SurfaceInteraction3f()
    si.wi = mi.Vector3f(*wo)
    si.n = mi.Vector3f(0, 0, 1)
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    return si


def mitsuba_eval(bsdf, wo, wi):
    si = _si(wo)
    ctx = mi.BSDFContext()
    return np.array(bsdf.eval(ctx, si, mi.Vector3f(*wi)), np.float64), float(bsdf.pdf(ctx, si, mi.Vector3f(*wi)))


def _compare(prog, kind, p, bsdf, pairs, ax, ay):
    live = 0
    for wo, wi in pairs:
        f, pdf = prog.eval(kind, p, np.array([*wo, 0.0], np.float32), wi[None])
        fm, pm = mitsuba_eval(bsdf, wo, wi)
        np.testing.assert_allclose(f[0], fm, rtol=2e-4, atol=1e-7, err_msg=f"wo={wo} wi={wi}")
        np.testing.assert_allclose(pdf[0], pm, rtol=2e-4, atol=1e-7, err_msg=f"pdf wo={wo} wi={wi}")
        live += bool(fm[0] > 0)
    return live


@pytest.mark.parametrize("ax,ay", [(0.3, 0.5), (0.1, 0.1), (0.7, 0.2)])
def test_rough_conductor_is_mitsubas_roughconductor(prog, ax, ay):
    eta, k = (0.2, 0.9, 1.1), (3.9, 2.4, 2.1)
    bsdf = mi.load_dict(
        {
            "type": "roughconductor",
            "distribution": "ggx",
            "alpha_u": ax,
            "alpha_v": ay,
            "eta": {"type": "rgb", "value": list(eta)},
            "k": {"type": "rgb", "value": list(k)},
        }
    )
    rng = np.random.default_rng(1)
    a, b = _random_dirs(rng, 60), _random_dirs(rng, 60)
    live = _compare(prog, COND_IOR, params(ax=ax, ay=ay, c0=eta, c1=k), bsdf, zip(a, b, strict=False), ax, ay)
    assert live > 30


@pytest.mark.parametrize("ax,ay", [(0.3, 0.5), (0.15, 0.15)])
def test_rough_dielectric_is_mitsubas_roughdielectric(prog, ax, ay):
    bsdf = mi.load_dict({"type": "roughdielectric", "distribution": "ggx", "alpha_u": ax, "alpha_v": ay, "int_ior": 1.5, "ext_ior": 1.0})
    rng = np.random.default_rng(2)
    pairs = []
    for lo_o in (False, True):
        for lo_i in (False, True):
            pairs += list(zip(_random_dirs(rng, 30, lower=lo_o), _random_dirs(rng, 30, lower=lo_i), strict=False))
    live = _compare(prog, DIELECTRIC, params(ax=ax, ay=ay, eta=1.5), bsdf, pairs, ax, ay)
    assert live > 30  # reflection and transmission from both sides


def test_rough_plastic_diffuse_is_mitsubas_nonlinear_plastic(prog):
    rho = (0.7, 0.3, 0.1)
    diffuse = {"type": "rgb", "value": list(rho)}
    bsdf = mi.load_dict({"type": "plastic", "int_ior": 1.5, "ext_ior": 1.0, "nonlinear": True, "diffuse_reflectance": diffuse})
    p = params(ax=0.001, eta=1.5, fdr=diffuse_fresnel_reflectance(1 / 1.5), c0=rho)
    rng = np.random.default_rng(3)
    n = 0
    for wo, wi in zip(_random_dirs(rng, 80), _random_dirs(rng, 80), strict=False):
        mirror = np.array([-wo[0], -wo[1], wo[2]])
        if wi @ mirror > 0.9:  # the specular lobe (alpha 0.001) is below 1e-6 beyond ~25 degrees from the mirror direction
            continue
        f, _ = prog.eval(PLASTIC, p, np.array([*wo, 0.0], np.float32), wi[None])
        fm, _ = mitsuba_eval(bsdf, wo, wi)
        # Mitsuba's F_dr is a fitted polynomial (~0.1 % off the integral ours is); atol: the GGX tail (~1e-6)
        np.testing.assert_allclose(f[0], fm, rtol=3e-3, atol=3e-6, err_msg=f"wo={wo} wi={wi}")
        n += 1
    assert n > 40


@pytest.mark.parametrize("theta", [0.0, 40.0, 75.0])
def test_thin_dielectric_is_mitsubas_thindielectric(prog, theta):
    bsdf = mi.load_dict({"type": "thindielectric", "int_ior": 1.5, "ext_ior": 1.0})
    t = np.radians(theta)
    wo = np.array([np.sin(t), 0.0, np.cos(t)])
    bs, _ = bsdf.sample(mi.BSDFContext(), _si(wo), 0.0, mi.Point2f(0.5, 0.5))  # sample1 = 0: the reflection lobe
    _, pdf, _, _ = prog.sample(THIN, params(eta=1.5), np.array([*wo, 0.0], np.float32), n=4096)
    refl_pdf = pdf[pdf > 0]
    # the lobe probabilities of the kernel's samples are R' and 1 - R'; Mitsuba's reflection pdf is R'
    r_prime = float(bs.pdf)
    assert np.any(np.isclose(refl_pdf, r_prime, rtol=1e-5))
    assert np.all(np.isclose(refl_pdf, r_prime, rtol=1e-5) | np.isclose(refl_pdf, 1 - r_prime, rtol=1e-5))
