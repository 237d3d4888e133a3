"""The light and camera examples render out of the box through the CLI, and the committed sky is
what its script makes.

``clfarm render examples/hdri.json -o OUT.exr --spp 16 --in-process`` (lit only by the
HDR sky examples/hdri/sky.exr, written by examples/hdri/make_sky.py) and
examples/dof.json (a thin lens focused on the gold ball; directional, spot and
constant environment lights).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from farm_fixtures import assert_same_image

from tests.test_cli import clfarm, reference

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def read_exr(path) -> np.ndarray:
    import OpenImageIO as oiio

    return np.asarray(oiio.ImageBuf(str(path)).get_pixels(oiio.FLOAT), np.float64)


@pytest.mark.parametrize("name", ["hdri", "dof"])
def test_example_renders_with_the_cli(tmp_path, name):
    out = tmp_path / f"{name}.exr"
    r = clfarm("render", EXAMPLES / f"{name}.json", "-o", out, "--spp", 16, "--in-process", timeout=300)
    assert r.returncode == 0, r.stderr
    rgb = read_exr(out)[..., :3]
    assert np.all(np.isfinite(rgb)) and rgb.shape == (200, 320, 3)
    assert 0.1 < np.median(rgb) < 5.0  # lit (the sky alone lights hdri.json)


def test_the_committed_sky_is_what_its_script_writes():
    spec = importlib.util.spec_from_file_location("make_sky", EXAMPLES / "hdri" / "make_sky.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    committed = read_exr(EXAMPLES / "hdri" / "sky.exr")[..., :3]
    np.testing.assert_allclose(committed, mod.sky(256, 128), rtol=2e-3, atol=1e-3)  # stored as half floats
    # the sun holds most of the light: the case importance sampling exists for
    lum = committed @ [0.2126, 0.7152, 0.0722] * np.sin(np.pi * (np.arange(128) + 0.5) / 128)[:, None]
    assert lum[lum > 100].sum() > 0.4 * lum.sum()


def test_a_farm_renders_an_environment_map_the_cli_uploaded(tmp_path):
    """`clfarm render` with no farm running: a temporary farm, the sky uploaded as an asset and
    decoded by a worker; the image equals the in-process render's."""
    import json

    (tmp_path / "skies").mkdir()
    spec = importlib.util.spec_from_file_location("make_sky", EXAMPLES / "hdri" / "make_sky.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.write_exr(tmp_path / "skies" / "sky.exr", mod.sky(64, 32), half=False)
    d = json.loads((EXAMPLES / "hdri.json").read_text())
    d["film"].update(width=48, height=32, tile_size=16)
    d["integrator"]["spp"] = 4
    d["lights"][0]["file"] = "skies/sky.exr"
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(d))
    out = tmp_path / "out.exr"
    r = clfarm("render", path, "-o", out, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "temporary local farm" in r.stderr
    assert_same_image(out, reference(path))
