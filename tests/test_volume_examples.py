"""The volume examples render out of the box, tiling does not change a volume
render, and the committed example grids are what their generator makes."""

from __future__ import annotations

import importlib.util
import io
import json
from pathlib import Path

import numpy as np
import pytest

from service.scene import validate_scene
from worker.assets import AssetSource
from worker.render import render_frame

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name, width, height, spp):
    d = json.loads((EXAMPLES / name).read_text())
    d["film"].update(width=width, height=height)
    d["integrator"]["spp"] = spp
    return validate_scene(d)


@pytest.mark.parametrize("name", ["volume-shells.json", "volume-head.json"])
def test_examples_render_out_of_the_box(device, tmp_path, name):
    from service.imaging.exr import read_exr, write_exr

    scene = _load(name, 40, 30, 1)
    image, _ = render_frame(scene, AssetSource(EXAMPLES))
    rgba = image.rgba
    assert np.isfinite(rgba).all() and rgba.min() >= 0.0
    # the volume covers the middle of the frame and is neither empty nor opaque everywhere
    centre = rgba[10:20, 15:25, 3]
    assert centre.mean() > 0.3, centre.mean()
    assert rgba[..., :3].max() > 0.2
    assert (image.depth[10:20, 15:25] > 0).mean() > 0.2  # where the opacity reaches 1/2
    write_exr(tmp_path / "frame.exr", image, {"scene": scene.name})
    channels, _ = read_exr(tmp_path / "frame.exr")
    assert channels  # written and readable


def test_tiled_volume_render_equals_untiled(device):
    scene = _load("volume-shells.json", 36, 28, 2)
    whole, _ = render_frame(scene, AssetSource(EXAMPLES), tile_size=36)
    tiled, _ = render_frame(scene, AssetSource(EXAMPLES), tile_size=8)
    np.testing.assert_allclose(tiled.rgba, whole.rgba, atol=1e-5)
    np.testing.assert_allclose(tiled.depth, whole.depth, atol=1e-4)


def test_committed_grids_are_what_the_generator_makes():
    spec = importlib.util.spec_from_file_location("make_volumes", EXAMPLES / "volumes" / "make_volumes.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    buf = io.BytesIO()
    np.save(buf, mod.shells())
    assert buf.getvalue() == (EXAMPLES / "volumes" / "shells.npy").read_bytes()
    assert mod.head().tobytes() == (EXAMPLES / "volumes" / "head.raw").read_bytes()
    head = validate_scene(json.loads((EXAMPLES / "volume-head.json").read_text())).volume
    assert head.format == "raw" and tuple(head.dims) == (96, 96, 96)
