"""The microfacet materials' contract: what is accepted, what is refused (naming the field), and the records.

* rough_conductor / rough_dielectric / rough_plastic take one of roughness (α =
  r²), alpha, alpha_u + alpha_v; roughness 0 is refused (a smooth surface is the
  delta material); a conductor takes one of a preset, eta + k, base_color.
* The photon mapper and the volume compositor refuse them in the contract,
  naming the material and the integrator, so nothing reaches a worker (over HTTP
  too: a 422 and no job).
* The worker writes each into kernels/layout/materials.py's record: presets'
  indices, the F82 flag, two_sided's flag, the plastic's F_dr and its linear mode.
* A microfacet type's p1 is a parameter, never read as a texture index.
"""

from __future__ import annotations

import httpx
import numpy as np
import pytest
from farm_fixtures import api_farm, tiny_scene  # noqa: F401

from kernels.layout import materials as layout
from service.scene import SceneError, validate_scene
from service.scene.conductor_presets import conductor_preset
from tests.scenes import scene
from worker.fresnel_diffuse import diffuse_fresnel_reflectance
from worker.scene_compile import material_record

M = layout.MATERIAL


def with_material(material, integrator=None, named=False):
    d = scene([{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m" if named else material}])
    if named:
        d["materials"] = {"m": material}
    if integrator:
        d["integrator"] = integrator
    return d


def errors_of(d) -> list[str]:
    with pytest.raises(SceneError) as e:
        validate_scene(d)
    return "; ".join(e.value.messages).split("; ")  # the cross checks' messages arrive joined in one


@pytest.mark.parametrize(
    "material,message",
    [
        ({"type": "rough_conductor", "roughness": 0.0}, "shapes[0].material.roughness: must be in [0.01, 1]"),
        ({"type": "rough_dielectric", "alpha": 0.0}, "shapes[0].material.alpha: must be >= 0.0001"),
        ({"type": "rough_plastic", "roughness": [0.3, 0.0]}, "shapes[0].material.roughness[1]: must be in [0.01, 1]"),
        ({"type": "rough_conductor", "roughness": 0.3, "alpha": 0.1}, "shapes[0].material.alpha: give one of roughness, alpha"),
        ({"type": "rough_conductor", "alpha_u": 0.1}, "shapes[0].material.alpha_u: alpha_u and alpha_v go together"),
        ({"type": "rough_conductor", "material": "Unobtainium"}, "shapes[0].material.material: unknown conductor 'Unobtainium' (one of Ag"),
        ({"type": "rough_conductor", "eta": [1, 1, 1]}, "shapes[0].material.eta: eta and k go together"),
        ({"type": "rough_conductor", "material": "Au", "base_color": 0.5}, "shapes[0].material.base_color: give one of material, eta/k"),
        ({"type": "rough_conductor", "f82_tint": 0.5}, "shapes[0].material.f82_tint: applies only with base_color"),
        ({"type": "rough_conductor", "base_color": 1.5}, "shapes[0].material.base_color[0]: must be <= 1"),
        ({"type": "rough_dielectric", "int_ior": 1.2, "ext_ior": 1.2}, "shapes[0].material.int_ior: must differ from ext_ior"),
        ({"type": "rough_dielectric", "ior": 1.5, "int_ior": 1.5}, "shapes[0].material.ior: give ior, or int_ior and ext_ior"),
        ({"type": "gltf_pbr", "roughness": 0.0}, "shapes[0].material.roughness: must be >= 0.01"),
        ({"type": "gltf_pbr", "metallic": 2}, "shapes[0].material.metallic: must be <= 1"),
        (
            {"type": "two_sided", "bsdf": {"type": "rough_dielectric"}},
            "shapes[0].material.bsdf: must be one of 'diffuse', 'blinn_phong', 'mirror', 'conductor', 'rough_conductor'",
        ),
        ({"type": "two_sided"}, "shapes[0].material.bsdf: is required"),
    ],
)
def test_bad_materials_are_refused_naming_the_field(material, message):
    errs = errors_of(with_material(material))
    assert any(e.startswith(message) for e in errs), errs


@pytest.mark.parametrize("integrator", [{"type": "photon", "photons": 1000}, {"type": "volume"}], ids=["photon", "volume"])
@pytest.mark.parametrize(
    "material",
    [
        {"type": "rough_conductor", "material": "Au"},
        {"type": "rough_dielectric"},
        {"type": "thin_dielectric"},
        {"type": "rough_plastic"},
        {"type": "plastic"},
        {"type": "gltf_pbr"},
        {"type": "two_sided", "bsdf": {"type": "gltf_pbr"}},
    ],
    ids=lambda m: m["type"],
)
def test_photon_and_volume_integrators_refuse_the_new_materials(integrator, material):
    kind = integrator["type"]
    want = f"integrator.type {kind}: {material['type']} is not supported (use integrator.type path)"
    assert f"materials.m: {want}" in errors_of(with_material(material, integrator, named=True))
    assert f"shapes[0].material: {want}" in errors_of(with_material(material, integrator))


def test_bdpt_refuses_the_smooth_plastic_by_field_wrapped_or_not():
    """plastic's delta coat beside its smooth base: bdpt marks vertices delta by material (bdpt_support)."""
    bdpt = {"type": "bdpt"}
    want = "integrator.type bdpt: plastic is not supported (use integrator.type path)"
    assert f"materials.m: {want}" in errors_of(with_material({"type": "plastic"}, bdpt, named=True))
    assert f"shapes[0].material.bsdf: {want}" in errors_of(with_material({"type": "two_sided", "bsdf": {"type": "plastic"}}, bdpt))
    validate_scene(with_material({"type": "rough_plastic", "diffuse_reflectance": {"type": "checkerboard"}}, bdpt))


def test_the_path_tracer_takes_them_and_the_others_keep_the_classic_ones():
    validate_scene(with_material({"type": "rough_conductor"}))
    validate_scene(with_material({"type": "conductor"}, {"type": "photon", "photons": 1000}))


def test_http_refusal_is_422_and_queues_nothing(api_farm):
    d = tiny_scene()
    d["materials"] = {"gold": {"type": "rough_conductor", "material": "Au", "roughness": 0.3}}
    d["shapes"][0]["material"] = "gold"
    d["integrator"] = {"type": "photon", "photons": 1000, "photon_tasks": 1}
    with httpx.Client(base_url=api_farm.url, timeout=30) as http:
        before = len(http.get("/v1/jobs", params={"limit": 500}).json()["jobs"])
        r = http.post("/v1/jobs", json=d)
        assert r.status_code == 422, r.text
        assert "materials.gold: integrator.type photon: rough_conductor is not supported (use integrator.type path)" in r.json()["errors"]
        assert len(http.get("/v1/jobs", params={"limit": 500}).json()["jobs"]) == before


def record(material) -> np.ndarray:
    sc = validate_scene(with_material(material))
    return material_record(sc.shapes[0].material).reshape(-1)


def test_rough_conductor_records():
    rec = record({"type": "rough_conductor", "material": "Cu", "roughness": [0.5, 0.2], "specular_reflectance": 0.9})
    eta, k = conductor_preset("Cu")
    assert rec[M.word("type")] == layout.CODES["MAT_ROUGH_CONDUCTOR"] and rec[M.word("flags")] == 0  # one-sided, IOR mode
    assert rec[M.word("p0")] == np.float32(0.25) and rec[M.word("p1")] == np.float32(0.04)  # alpha = roughness^2
    np.testing.assert_allclose(rec[M.word("c0") : M.word("c0") + 3], eta, rtol=1e-6)
    np.testing.assert_allclose(rec[M.word("c1") : M.word("c1") + 3], k, rtol=1e-6)
    np.testing.assert_allclose(rec[M.word("c2") : M.word("c2") + 3], 0.9, rtol=1e-6)
    f82 = record({"type": "two_sided", "bsdf": {"type": "rough_conductor", "base_color": [0.9, 0.6, 0.3], "f82_tint": 0.8}})
    assert f82[M.word("flags")] == layout.FLAGS["MAT_FLAG_F82"] | layout.FLAGS["MAT_FLAG_TWO_SIDED"]
    assert f82[M.word("p0")] == f82[M.word("p1")] == np.float32(0.1)  # Mitsuba's default alpha
    np.testing.assert_allclose(f82[M.word("c0") : M.word("c0") + 3], [0.9, 0.6, 0.3], rtol=1e-6)
    np.testing.assert_allclose(f82[M.word("c1") : M.word("c1") + 3], 0.8, rtol=1e-6)


def test_dielectric_records_are_two_sided_with_the_index_ratio():
    rd = record({"type": "rough_dielectric", "int_ior": 1.6, "ext_ior": 1.25, "alpha_u": 0.1, "alpha_v": 0.3})
    assert rd[M.word("flags")] == layout.FLAGS["MAT_FLAG_TWO_SIDED"]
    assert rd[M.word("p0")] == np.float32(1.28)
    assert (rd[M.word("c2")], rd[M.word("c2") + 1]) == (np.float32(0.1), np.float32(0.3))
    td = record({"type": "thin_dielectric", "specular_transmittance": [0.5, 0.6, 0.7]})
    assert td[M.word("type")] == layout.CODES["MAT_THIN_DIELECTRIC"] and td[M.word("p0")] == np.float32(1.5)
    np.testing.assert_allclose(td[M.word("c1") : M.word("c1") + 3], [0.5, 0.6, 0.7], rtol=1e-6)


@pytest.mark.parametrize("nonlinear", [False, True])
def test_rough_plastic_record_sums_the_series_mitsubas_way(nonlinear):
    rho = np.array([0.8, 0.4, 0.1])
    rec = record({"type": "rough_plastic", "diffuse_reflectance": rho.tolist(), "ior": 1.5, "alpha": 0.2, "nonlinear": nonlinear})
    fdr = diffuse_fresnel_reflectance(1 / 1.5)
    assert rec[M.word("c2") + 2] == pytest.approx(fdr, rel=1e-6) and 0.55 < fdr < 0.65
    assert (rec[M.word("c2")], rec[M.word("c2") + 1]) == (np.float32(0.2), np.float32(0.2))
    c0 = rec[M.word("c0") : M.word("c0") + 3].astype(np.float64)
    device_sum = c0 / (1 - fdr * c0)  # what rough_plastic.cl computes
    np.testing.assert_allclose(device_sum, rho / (1 - fdr * rho) if nonlinear else rho / (1 - fdr), rtol=1e-5)


def test_gltf_record():
    rec = record({"type": "gltf_pbr", "base_color": [0.2, 0.4, 0.6], "metallic": 0.3, "roughness": 0.7})
    assert (rec[M.word("p0")], rec[M.word("p1")]) == (np.float32(0.3), np.float32(0.7))
    assert rec[M.word("flags")] == 0
