"""A two_sided material with a `back` face (Mitsuba's twosided with two BSDFs): the front face shades
with `bsdf`, the back face with `back`, as if the back were its front.

The closed form (tests/test_conductor_sides.py's): an orthographic camera looks straight at a rectangle
under a constant environment of radiance 1, so a pixel on a smooth metal is exactly its reflectance at
normal incidence (a conductor's F0 times its tint, a mirror's reflectance), with no noise; a diffuse face
there is its albedo (the whole hemisphere sees radiance 1: ∫ ρ/π cos dω = ρ), up to the noise. Each face is
seen from its own side (the rectangle flipped puts its back toward the camera)."""

from __future__ import annotations

import numpy as np
import pytest

from service.importers import FolderSource, Options, import_bytes
from service.scene import Limits, SceneError, validate_scene
from tests.scenes import scene
from tests.test_conductor_sides import f0, metal_scene
from tests.test_lights_closed_form import render

CONDUCTOR = {"type": "conductor", "eta": [0.2, 0.9, 1.1], "k": [3.9, 2.4, 2.1], "tint": [1.0, 0.8, 0.6]}
MIRROR = {"type": "mirror", "reflectance": [0.3, 0.5, 0.9]}


def _pixels(material: dict, facing_camera: bool, spp: int = 2) -> np.ndarray:
    d = metal_scene(material, facing_camera)
    d["integrator"]["spp"] = spp
    return render(d)[..., :3]


def test_each_face_shades_with_its_own_material_exactly():
    m = {"type": "two_sided", "bsdf": CONDUCTOR, "back": MIRROR}
    front, back = _pixels(m, True), _pixels(m, False)
    np.testing.assert_allclose(front, np.broadcast_to(f0() * (1.0, 0.8, 0.6), front.shape), rtol=2e-5, atol=1e-6)
    np.testing.assert_allclose(back, np.broadcast_to((0.3, 0.5, 0.9), back.shape), rtol=2e-5, atol=1e-6)
    # the faces swapped: each material follows its face, not the camera
    swapped = _pixels({"type": "two_sided", "bsdf": MIRROR, "back": CONDUCTOR}, False)
    np.testing.assert_allclose(swapped, np.broadcast_to(f0() * (1.0, 0.8, 0.6), swapped.shape), rtol=2e-5, atol=1e-6)


def test_a_diffuse_back_face_is_its_albedo():
    m = {"type": "two_sided", "bsdf": MIRROR, "back": {"type": "diffuse", "reflectance": [0.7, 0.4, 0.2]}}
    back = _pixels(m, False, spp=32)
    np.testing.assert_allclose(back.reshape(-1, 3).mean(0), (0.7, 0.4, 0.2), rtol=0.03)
    np.testing.assert_allclose(_pixels(m, True), np.broadcast_to((0.3, 0.5, 0.9), back.shape), rtol=2e-5, atol=1e-6)


def test_mitsubas_twosided_with_two_bsdfs_imports_as_a_back_face():
    xml = """<scene version="3.0.0">
      <bsdf type="twosided" id="m">
        <bsdf type="conductor"><rgb name="specular_reflectance" value="0.3, 0.5, 0.9"/></bsdf>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.4, 0.2"/></bsdf>
      </bsdf>
      <shape type="rectangle"><ref id="m"/></shape>
    </scene>"""
    r = import_bytes("mitsuba", xml.encode(), "s.xml", FolderSource("."), Limits(), Options())
    assert r.scene["materials"]["m"] == {
        "type": "two_sided",
        "bsdf": {"type": "mirror", "reflectance": [0.3, 0.5, 0.9]},
        "back": {"type": "diffuse", "reflectance": [0.7, 0.4, 0.2]},
    }
    assert not [w for w in r.warnings if "each side" in w]
    # rendered from behind: the back BSDF's albedo (the importer's material in the closed-form scene)
    back = _pixels(r.scene["materials"]["m"], False, spp=32)
    np.testing.assert_allclose(back.reshape(-1, 3).mean(0), (0.7, 0.4, 0.2), rtol=0.03)


def test_a_transmitting_face_is_refused_by_name():
    xml = """<scene version="3.0.0"><shape type="rectangle"><bsdf type="twosided">
        <bsdf type="diffuse"/><bsdf type="dielectric"/></bsdf></shape></scene>"""
    with pytest.raises(Exception, match="twosided face must only reflect"):
        import_bytes("mitsuba", xml.encode(), "s.xml", FolderSource("."), Limits(), Options())


def test_a_back_face_takes_no_cut_out_and_bdpt_names_it():
    opacity = {"type": "checkerboard", "color0": [0, 0, 0], "color1": [1, 1, 1]}
    rect = {"type": "rectangle", "material": {"type": "two_sided", "bsdf": MIRROR, "back": {**MIRROR, "opacity": opacity}}}
    with pytest.raises(SceneError, match="back.opacity"):
        validate_scene(scene([rect]))
    d = scene([{"type": "rectangle", "material": {"type": "two_sided", "bsdf": MIRROR, "back": {"type": "plastic"}}}])
    d["integrator"] = {"type": "bdpt", "spp": 2, "max_depth": 4, "seed": 0}
    with pytest.raises(SceneError) as e:
        validate_scene(d)
    assert "shapes[0].material.back" in str(e.value.errors if hasattr(e.value, "errors") else e.value)
