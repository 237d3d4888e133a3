"""A smooth conductor's or mirror's sides: both reflect by default (clfarm's smooth metals always
have), `two_sided: false` makes the back face black, as Mitsuba's one-sided conductor; the
Mitsuba importer keeps a bare conductor one-sided and a `twosided` one two-sided.

The closed form: an orthographic camera looks straight at a rectangle under a constant
environment of radiance 1; every camera ray meets the surface at normal incidence and its mirror
direction leaves the scene, so a pixel on the rectangle is exactly the conductor's Fresnel
reflectance at normal incidence, F0 = ((n - 1)^2 + k^2) / ((n + 1)^2 + k^2) per channel, times its
tint; and exactly 0 for a one-sided back face. No noise: the BSDF is a delta and the light constant.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.importers import FolderSource, Options, import_bytes
from service.scene import Limits
from tests.scenes import scene
from tests.test_lights_closed_form import render

ETA, K = (0.2, 0.9, 1.1), (3.9, 2.4, 2.1)
W = 8


def f0(eta=ETA, k=K) -> np.ndarray:
    n, k = np.asarray(eta), np.asarray(k)
    return ((n - 1) ** 2 + k**2) / ((n + 1) ** 2 + k**2)


def metal_scene(material: dict, facing_camera: bool, integrator: str = "path") -> dict:
    # a rectangle in z = 0 facing +z (flip_normals: facing -z); the camera on +z looks down at it
    rect = {"type": "rectangle", "transform": [{"scale": [2.0, 2.0, 1.0]}], "material": material, "flip_normals": not facing_camera}
    cam = {"type": "orthographic", "eye": [0, 0, 3], "target": [0, 0, 0], "up": [0, 1, 0], "film_width": 1.0}
    d = scene([rect], lights=[{"type": "environment", "radiance": [1.0, 1.0, 1.0]}], cam=cam, width=W, height=W, spp=2, tile_size=W)
    if integrator != "path":
        d["integrator"] = {"type": integrator, "spp": 2, "max_depth": 8, "seed": 0}
    return d


CONDUCTOR = {"type": "conductor", "eta": list(ETA), "k": list(K), "tint": [1.0, 0.8, 0.6]}
MIRROR = {"type": "mirror", "reflectance": [0.9, 0.7, 0.5]}


@pytest.mark.parametrize(("material", "want"), [(CONDUCTOR, f0() * (1.0, 0.8, 0.6)), (MIRROR, np.array([0.9, 0.7, 0.5]))])
def test_a_smooth_metal_reflects_on_both_sides_unless_one_sided(material, want):
    front = render(metal_scene(material, facing_camera=True))[..., :3]
    back = render(metal_scene(material, facing_camera=False))[..., :3]
    one_sided_front = render(metal_scene({**material, "two_sided": False}, facing_camera=True))[..., :3]
    one_sided_back = render(metal_scene({**material, "two_sided": False}, facing_camera=False))[..., :3]
    for img in (front, back, one_sided_front):
        np.testing.assert_allclose(img, np.broadcast_to(want, img.shape), rtol=2e-5, atol=1e-6)
    assert np.all(one_sided_back == 0.0)


def test_photon_gather_sees_a_one_sided_back_face_black():
    # the photon integrator shades delta surfaces by continuing the camera path: the back face of
    # a one-sided conductor ends it (the environment is the only light: no photons are stored)
    d = metal_scene({**CONDUCTOR, "two_sided": False}, facing_camera=False, integrator="photon")
    assert np.all(render(d)[..., :3] == 0.0)


XML = """<scene version="3.0.0">
  <bsdf type="conductor" id="bare"><rgb name="eta" value="0.2, 0.9, 1.1"/><rgb name="k" value="3.9, 2.4, 2.1"/></bsdf>
  <bsdf type="twosided" id="wrapped"><bsdf type="conductor"><string name="material" value="Au"/></bsdf></bsdf>
  <bsdf type="conductor" id="mirror"><string name="material" value="none"/></bsdf>
  <shape type="rectangle"><ref id="bare"/></shape>
  <shape type="rectangle"><ref id="wrapped"/></shape>
  <shape type="rectangle"><ref id="mirror"/></shape>
</scene>"""


def test_the_importer_keeps_mitsubas_conductor_one_sided_and_twosided_two_sided(tmp_path):
    result = import_bytes("mitsuba", XML.encode(), "s.xml", FolderSource(tmp_path), Limits(), Options())
    mats = result.scene["materials"]
    assert mats["bare"]["type"] == "conductor" and mats["bare"]["two_sided"] is False
    assert mats["wrapped"]["type"] == "conductor" and mats["wrapped"]["two_sided"] is True
    assert mats["mirror"]["type"] == "mirror" and mats["mirror"]["two_sided"] is False
    assert not any("two-sided wrapper" in w for w in result.warnings)
