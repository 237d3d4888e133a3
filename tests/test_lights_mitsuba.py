"""The new lights and cameras against Mitsuba 3 (an independent renderer).

tests/data/lights/NAME.json are small scenes (64×64) of each new light and
camera: an HDR environment map (with scale and rotation), a spot light, a
directional light, a thin-lens camera (fov along x) and an orthographic one;
NAME-mitsuba.exr is Mitsuba 3's render of the same scene (scalar_rgb, 2048 spp),
both written by ``python -m bench.mitsuba_light_camera_references`` (its
`to_mitsuba` maps the scene field by field). Ours, rendered in process at the JSON's spp (256; the envmap's 1024),
must agree in the mean of every channel (0.5 %) and, averaged over 16×16 blocks,
region by region (relative errors softened by 0.05 as in
tests/test_cornell_reference.py; the Cornell test's 16×16 level: mean < 0.005,
max < 0.04).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from service.scene import validate_scene
from tests.image_blocks import assert_blocks_agree, assert_means_agree, blocks
from worker.assets import AssetSource
from worker.render import render_frame

DATA = Path(__file__).with_name("data") / "lights"
NAMES = ("envmap", "spot", "directional", "thin_lens", "orthographic")


def read_exr(path: Path) -> np.ndarray:
    import OpenImageIO as oiio

    return np.asarray(oiio.ImageBuf(str(path)).get_pixels(oiio.FLOAT), np.float64)[..., :3]


@pytest.fixture(scope="module", params=NAMES)
def ours_and_reference(request):
    d = json.loads((DATA / f"{request.param}.json").read_text())
    image, _ = render_frame(validate_scene(d), AssetSource(DATA))
    return request.param, image.rgba[..., :3].astype(np.float64), read_exr(DATA / f"{request.param}-mitsuba.exr")


def test_channel_means_agree(ours_and_reference):
    name, ours, ref = ours_and_reference
    assert_means_agree(name, ours, ref)


def test_block_errors_are_noise_sized(ours_and_reference):
    name, ours, ref = ours_and_reference
    assert_blocks_agree(name, ours, ref, 0.005, 0.04)


def test_the_picture_is_mitsubas_pixel_by_pixel(ours_and_reference):
    """Where the light falls and what is in focus: 4×4 blocks (noise 1-3 %) agree nearly
    everywhere, so a mirrored map, a falloff at the wrong angle or a lens focused elsewhere fails."""
    name, ours, ref = ours_and_reference
    bo, br = blocks(ours, 4), blocks(ref, 4)
    rel = np.abs(bo - br) / (br + 0.05)
    assert np.quantile(rel, 0.99) < 0.08, f"{name}: 99th percentile of 4x4 block errors {np.quantile(rel, 0.99):.4f}"
