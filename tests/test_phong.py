"""The Phong material (kernels/bsdfs/phong.cl): f = kd/π + ks·(n+2)/(2π)·(R·wi)^n.

* Its sampling about the mirror direction matches its own pdf (chi-square), and
  each sample's weight is eval / pdf.
* Reciprocity: f(wo, wi) = f(wi, wo).
* Energy: the directional albedo is <= 1 at every angle with kd + ks = 1, and
  exactly 1 (the (n+2)/(2π) normalisation) for a pure lobe at normal incidence.
* A ball under a constant sky against a float64 reference of the published
  formula (tests/test_materials_numeric.py's setup), with the ambient term:
  each covered pixel gains exactly the ambient colour.
* The contract: kd + ks > 1 and the photon integrator are refused, naming the field.
"""

from __future__ import annotations

import numpy as np
import pytest

import kernels
from service.scene import SceneError, validate_scene
from service.scene.materials import Phong
from tests.chi2 import SphericalDomain, chi2_test
from tests.image_blocks import assert_blocks_agree, blocks
from tests.scenes import scene
from tests.test_bsdf_sampling import KERNEL, BsdfProgram, _wo, evaluate, sample
from tests.test_materials_numeric import ball_scene, reference_image
from worker.render import render_frame

N = 200_000


@pytest.fixture(scope="module")
def program(device):
    return BsdfProgram(device.program(kernels.source_from_text(KERNEL)))


CHI2 = [
    ("n20_0", Phong(kd=0.2, ks=0.7, exponent=20.0), 0.0),
    ("n60_45", Phong(kd=0.1, ks=0.8, exponent=60.0), 45.0),
    ("n8_80", Phong(kd=0.4, ks=0.5, exponent=8.0), 80.0),
]


@pytest.mark.parametrize("name,material,theta", CHI2, ids=[c[0] for c in CHI2])
def test_sampling_matches_pdf(device, program, name, material, theta):
    wo = _wo(theta)
    wi, pdf, weight, delta = sample(device, program, material, wo, n=N)
    ok = delta >= 0
    assert np.all(delta[ok] == 0)
    domain = SphericalDomain(res=(30, 60))
    nodes, weights = domain.quadrature()
    _, pdf_nodes = evaluate(device, program, material, wo, nodes)
    result = chi2_test(domain.histogram(wi[ok]), N * (pdf_nodes * weights).sum(-1))
    assert result.passed, f"{name}: {result}"
    f, pdf_eval = evaluate(device, program, material, wo, wi[ok][:20000])
    np.testing.assert_allclose(pdf[ok][:20000], pdf_eval, rtol=2e-3, atol=1e-6)
    np.testing.assert_allclose(weight[ok][:20000], f / pdf_eval[:, None], rtol=2e-3, atol=1e-5)
    # the lobe is about R: the glossy samples' mean direction leans to the mirror side
    if theta > 0:
        assert wi[ok][:, 0].mean() < -0.2 * np.sin(np.radians(theta))


def _unit(rng, n):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 1e-3
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_reciprocity(device, program):
    rng = np.random.default_rng(5)
    m = Phong(kd=(0.3, 0.2, 0.1), ks=(0.6, 0.7, 0.8), exponent=12.0)
    a, b = _unit(rng, 400), _unit(rng, 400)
    fab = np.stack(
        [evaluate(device, program, m, np.array([*x, 0.0], np.float32), y[None])[0][0] for x, y in zip(a[:40], b[:40], strict=False)]
    )
    fba = np.stack(
        [evaluate(device, program, m, np.array([*y, 0.0], np.float32), x[None])[0][0] for x, y in zip(a[:40], b[:40], strict=False)]
    )
    # eval returns f·cos θi: divide the cosines out
    np.testing.assert_allclose(fab / b[:40, 2:3], fba / a[:40, 2:3], rtol=1e-4, atol=1e-6)
    assert fab.max() > 0.5  # not trivially zero: some pairs sit near the lobe
    # and the float64 formula agrees with the device
    r = a[:40] * [-1, -1, 1]
    cos_a = np.clip((r * b[:40]).sum(1), 0, None)
    expect = (np.array(m.kd) / np.pi + np.outer((12 + 2) / (2 * np.pi) * cos_a**12, m.ks)) * b[:40, 2:3]
    np.testing.assert_allclose(fab, expect, rtol=2e-4, atol=1e-6)


@pytest.mark.parametrize("theta", [0.0, 30.0, 60.0, 85.0])
def test_furnace_energy_at_most_one(device, program, theta):
    for m in (Phong(kd=0.0, ks=1.0, exponent=10.0), Phong(kd=0.5, ks=0.5, exponent=200.0), Phong(kd=0.0, ks=1.0, exponent=1.0)):
        _, _, weight, delta = sample(device, program, m, _wo(theta), n=N)
        w = np.where((delta >= 0)[:, None], weight, 0.0)[:, 0]  # lost samples carry 0
        mean, err = w.mean(), w.std() / np.sqrt(N)
        assert mean <= 1.0 + 4 * err + 1e-4, f"theta {theta}, {m}: albedo {mean:.4f} +- {err:.4f}"
        if theta == 0.0 and m.kd[0] == 0.0:
            # R = N: ∫ (n+2)/(2π) cos^n θ cos θ dω = 1 exactly
            assert abs(mean - 1.0) < 4 * err + 1e-4, f"normal incidence: albedo {mean:.5f} +- {err:.5f}"
        if theta == 85.0 and m.kd[0] == 0.0:
            assert mean < 0.9  # half the lobe is below the horizon at grazing incidence: energy is lost


PHONG = {"type": "phong", "kd": [0.5, 0.3, 0.1], "ks": [0.4, 0.5, 0.6], "exponent": 30.0, "ambient": [0.1, 0.05, 0.0]}


def brdf_phong(m, mu_o, wi_z, woh, h_z):
    """kd/π + ks (n+2)/(2π) (R·wi)^n with R·wi = 2 μi μo − wo·wi and wo·wi = 2 (wo·h)² − 1."""
    cos_a = np.clip(2 * wi_z * mu_o - (2 * woh**2 - 1), 0.0, None)
    n = m["exponent"]
    return np.array(m["kd"]) / np.pi + ((n + 2) / (2 * np.pi) * cos_a**n)[..., None] * np.array(m["ks"])


def test_render_against_numeric_reference():
    image, _ = render_frame(validate_scene(ball_scene(PHONG, spp=128)))
    ours = image.rgba[..., :3].astype(np.float64)
    covered = 1.0 - reference_image(lambda m, mu_o, wi_z, woh, h_z: np.zeros(wi_z.shape + (3,)), PHONG)  # misses are 1
    ref = reference_image(brdf_phong, PHONG) + covered * np.array(PHONG["ambient"])
    np.testing.assert_allclose(ours.mean(axis=(0, 1)), ref.mean(axis=(0, 1)), rtol=5e-3)
    assert_blocks_agree("phong", ours, ref, 0.004, 0.02)
    # the ambient is really there: without it the centre is darker by exactly the ambient colour
    centre = slice(28, 36)
    assert np.all(
        ours[centre, centre].mean(axis=(0, 1))[:2]
        > (ref - covered * np.array(PHONG["ambient"]))[centre, centre].mean(axis=(0, 1))[:2] + 0.03
    )


def _errors(d) -> list[str]:
    with pytest.raises(SceneError) as e:
        validate_scene(d)
    return e.value.messages


def test_contract_refusals():
    over = scene([{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": {"type": "phong", "kd": 0.6, "ks": 0.5}}])
    assert any("shapes[0].material" in m and "ks" in m for m in _errors(over)), _errors(over)
    neg = scene([{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": {"type": "phong", "ambient": [-1, 0, 0]}}])
    assert any("ambient" in m for m in _errors(neg)), _errors(neg)
    photon = scene([{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": {"type": "phong"}}])
    photon["integrator"] = {"type": "photon"}
    assert any("shapes[0].material" in m and "phong" in m for m in _errors(photon)), _errors(photon)
