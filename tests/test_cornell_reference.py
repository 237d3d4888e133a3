"""The Cornell box against an independent renderer.

tests/data/cornell-mitsuba.exr is Mitsuba 3.9.1's render (scalar_rgb, 4096 spp) of
``mi.cornell_box()``, the scene ../shared/reference/cornell-box.json describes and
examples/cornell-box.json reproduces; `python -m bench.mitsuba_reference` remakes
it. Ours at 32 spp must agree in the mean of every channel and, block-averaged
(where our noise averages out), pixel region by pixel region.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from service.scene import validate_scene
from tests.image_blocks import blocks
from tests.scenes import cornell_path
from worker.render import render_frame

REFERENCE = Path(__file__).with_name("data") / "cornell-mitsuba.exr"


def read_reference() -> np.ndarray:
    import OpenImageIO as oiio

    buf = oiio.ImageBuf(str(REFERENCE))
    return np.asarray(buf.get_pixels(oiio.FLOAT), np.float64)[..., :3]


@pytest.fixture(scope="module")
def ours_and_reference():
    d = json.loads(cornell_path().read_text())
    d["integrator"]["spp"] = 32
    image, _ = render_frame(validate_scene(d))
    return image.rgba[..., :3].astype(np.float64), read_reference()


def test_channel_means_agree(ours_and_reference):
    ours, ref = ours_and_reference
    np.testing.assert_allclose(ours.mean(axis=(0, 1)), ref.mean(axis=(0, 1)), rtol=5e-3)


# Seeds 0-3 gave means 0.0058-0.0061 / 0.0030-0.0032 and maxima 0.052-0.067 / 0.025-0.027.
@pytest.mark.parametrize("k,mean_tol,max_tol", [(8, 0.009, 0.1), (16, 0.005, 0.04)])
def test_block_errors_are_noise_sized(ours_and_reference, k, mean_tol, max_tol):
    ours, ref = ours_and_reference
    bo, br = blocks(ours, k), blocks(ref, k)
    # Relative error, softened by 0.05 so that the darkest channels (0.01-0.04) do not dominate.
    rel = np.abs(bo - br) / (br + 0.05)
    assert rel.mean() < mean_tol, f"mean relative error of {k}x{k} blocks: {rel.mean():.4f}"
    assert rel.max() < max_tol, f"worst {k}x{k} block: {rel.max():.4f}"


def test_the_light_and_walls_are_where_mitsuba_has_them(ours_and_reference):
    ours, ref = ours_and_reference
    lum = lambda a: a @ np.array([0.2126, 0.7152, 0.0722])
    bright_ref = lum(ref) > 5.0  # pixels that see the emitter
    bright_ours = lum(ours) > 5.0
    assert bright_ref.sum() > 20
    assert (bright_ref ^ bright_ours).sum() <= 0.1 * bright_ref.sum()
