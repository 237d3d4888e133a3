"""The texture-driven material features rendered against an independent renderer, Mitsuba 3.

tests/data/materials/maps/NAME-mitsuba.exr is Mitsuba 3.9.1's render (scalar_rgb,
4096 spp) of a small scene (64 x 64) of one feature: a textured roughness, a
textured diffuse reflectance, a normal map, an alpha mask (on a card that shadows
the floor), anisotropic roughness along the surface's uv, a textured emitter and
the two_sided wrapper; NAME.json is the same scene as a clfarm document and the
textures are the EXRs beside them (``python -m bench.mitsuba_map_references``
remakes all, and says how each feature is given to Mitsuba). Ours, rendered in
process at the JSON's 256 spp, must agree in the mean of every channel (0.5 %) and,
averaged over 16 x 16 blocks, region by region (relative errors softened by 0.05,
as tests/test_cornell_reference.py; the issue's bounds, mean < 0.005 and max <
0.04, tightened to what 256 spp reaches).

The normal map is compared under the square light alone: under an environment
Mitsuba 3.9.1's ``normalmap`` is darker than the closed form (2.8 % at a 20-degree
tilt), so there ours is checked against the closed form instead
(`test_a_tilted_normal_under_a_uniform_sky_is_the_view_factor`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from service.scene import validate_scene
from tests.image_blocks import assert_blocks_agree, assert_means_agree, blocks
from tests.scenes import scene
from worker.assets import AssetSource
from worker.render import render_frame

DATA = Path(__file__).with_name("data") / "materials" / "maps"
NAMES = ("roughness_texture", "reflectance_texture", "normal_map", "opacity", "anisotropic", "emission_texture", "two_sided")


def read_exr(path: Path) -> np.ndarray:
    import OpenImageIO as oiio

    return np.asarray(oiio.ImageBuf(str(path)).get_pixels(oiio.FLOAT), np.float64)[..., :3]


@pytest.fixture(scope="module", params=NAMES)
def ours_and_reference(request):
    d = json.loads((DATA / f"{request.param}.json").read_text())
    image, _ = render_frame(validate_scene(d), AssetSource(DATA))
    return request.param, image.rgba[..., :3].astype(np.float64), read_exr(DATA / f"{request.param}-mitsuba.exr")


def test_each_feature_uses_what_it_is_named_for():
    """The scenes carry the feature (a reference of a plain scene would prove nothing)."""
    field = {
        "roughness_texture": "roughness_texture",
        "reflectance_texture": "reflectance",
        "normal_map": "normal_map",
        "opacity": "opacity",
        "anisotropic": "alpha_u",
        "emission_texture": "emission_texture",
        "two_sided": "bsdf",
    }
    for name in NAMES:
        text = (DATA / f"{name}.json").read_text()
        assert f'"{field[name]}"' in text, name
        assert (DATA / f"{name}-mitsuba.exr").exists(), name


def test_channel_means_agree(ours_and_reference):
    name, ours, ref = ours_and_reference
    assert_means_agree(name, ours, ref)


def test_block_errors_are_noise_sized(ours_and_reference):
    name, ours, ref = ours_and_reference
    assert_blocks_agree(name, ours, ref, 0.004, 0.015)


def test_the_texture_lands_where_mitsuba_has_it(ours_and_reference):
    """4 x 4 blocks (noise a few %) agree nearly everywhere: a texture flipped in v, a mask
    shifted by a texel or an anisotropy along the wrong axis fails."""
    name, ours, ref = ours_and_reference
    bo, br = blocks(ours, 4), blocks(ref, 4)
    rel = np.abs(bo - br) / (br + 0.05)
    assert np.quantile(rel, 0.99) < 0.08, f"{name}: 99th percentile of 4x4 block errors {np.quantile(rel, 0.99):.4f}"


@pytest.mark.parametrize("name,field", [("normal_map", "normal_map"), ("opacity", "opacity")])
def test_without_the_map_the_comparison_fails(name, field):
    """The references see the maps: the same scene without the normal map (or the mask) is
    far outside the block bound above."""
    d = json.loads((DATA / f"{name}.json").read_text())
    for shape in d["shapes"]:
        shape["material"].pop(field, None)
    d["integrator"]["spp"] = 64
    image, _ = render_frame(validate_scene(d), AssetSource(DATA))
    bo, br = blocks(image.rgba[..., :3].astype(np.float64), 16), blocks(read_exr(DATA / f"{name}-mitsuba.exr"), 16)
    assert (np.abs(bo - br) / (br + 0.05)).max() > 0.05, name


@pytest.mark.parametrize("tilt_deg", [20.0, 40.0])
def test_a_tilted_normal_under_a_uniform_sky_is_the_view_factor(tilt_deg):
    """A numeric reference instead of Mitsuba's (module doc): a diffuse plane whose normal map
    tilts every normal by θ, under a sky of radiance L above the plane (the plane hides the
    lower half), has radiance ρ L (1 + cos θ) / 2: the irradiance of a plane tilted by θ under
    a uniform sky, whose light from below the true surface never arrives."""
    rho, L = 0.6, 1.0
    t = math.radians(tilt_deg)
    n = np.array([math.sin(t), 0.0, math.cos(t)])
    texel = (0.5 * (n + 1.0)).tolist()
    material = {
        "type": "diffuse",
        "two_sided": False,
        "reflectance": [rho] * 3,
        "normal_map": {"type": "checkerboard", "color0": texel, "color1": texel},
    }
    floor = {"type": "rectangle", "material": material, "transform": [{"scale": 10.0}, {"rotate_x": -90}]}
    cam = {"type": "orthographic", "eye": [0, 5, 0], "target": [0, 0, 0], "up": [0, 0, -1], "film_width": 4.0}
    d = scene([floor], lights=[{"type": "environment", "radiance": L}], cam=cam, width=16, height=16, spp=64, max_depth=3)
    image, _ = render_frame(validate_scene(d))
    got = image.rgba[..., :3].mean()
    exact = rho * L * (1.0 + math.cos(t)) / 2.0
    assert got == pytest.approx(exact, rel=3e-3), f"tilt {tilt_deg}: {got:.5f} for {exact:.5f}"
    assert abs(got - rho * L) > 10 * abs(got - exact), "the tilt must show"
