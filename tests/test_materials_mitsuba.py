"""The microfacet materials rendered against an independent renderer, Mitsuba 3.

tests/data/materials/NAME.exr is Mitsuba 3.9.1's render (scalar_rgb, 4096 spp) of
a sphere of the material on a diffuse floor under an area light and a constant
environment; NAME.json is the same scene as a clfarm document
(`python -m bench.mitsuba_material_references` remakes both). Ours, rendered in
process at 1024 spp, must agree in the mean of every channel (0.5 %) and, averaged
over 16 x 16 blocks, region by region: the issue's bounds (mean < 0.005, max <
0.04) tightened to what 1024 spp reaches (at 64, 256, 1024 spp the errors fell
as noise does: means 0.0045, 0.0027, 0.0011; maxima 0.016, 0.008, 0.004). Both renderers use the separable
Smith G1·G1 (kernels/bsdfs/bsdf.cl), so the same scene gives the same image.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from service.scene import validate_scene
from tests.image_blocks import assert_blocks_agree, assert_means_agree, blocks
from worker.render import render_frame

DATA = Path(__file__).with_name("data") / "materials"
CASES = sorted(p.stem for p in DATA.glob("*.exr"))


def read_exr(path: Path) -> np.ndarray:
    import OpenImageIO as oiio

    buf = oiio.ImageBuf(str(path))
    return np.asarray(buf.get_pixels(oiio.FLOAT), np.float64)[..., :3]


@pytest.fixture(scope="module", params=CASES)
def ours_and_reference(request):
    name = request.param
    d = json.loads((DATA / f"{name}.json").read_text())
    image, _ = render_frame(validate_scene(d))
    return name, image.rgba[..., :3].astype(np.float64), read_exr(DATA / f"{name}.exr")


def test_every_new_material_has_a_reference():
    assert {"rough_conductor_au", "rough_conductor_cu", "rough_dielectric", "thin_dielectric"} <= set(CASES)


def test_channel_means_agree(ours_and_reference):
    name, ours, ref = ours_and_reference
    assert_means_agree(name, ours, ref)


def test_block_errors_are_noise_sized(ours_and_reference):
    name, ours, ref = ours_and_reference
    assert_blocks_agree(name, ours, ref, 0.003, 0.012)


def test_the_ball_is_where_mitsuba_has_it(ours_and_reference):
    """Per pixel (noisy, so loosely): the silhouette and the highlights line up."""
    name, ours, ref = ours_and_reference
    lum = lambda a: a @ np.array([0.2126, 0.7152, 0.0722])
    assert np.corrcoef(lum(blocks(ours, 4)).ravel(), lum(blocks(ref, 4)).ravel())[0, 1] > 0.97, name
