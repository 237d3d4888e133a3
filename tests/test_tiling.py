"""Tiles and the film: a tiled render equals an untiled one, runs repeat exactly,
and the tile size does not change the image.

The RNG is keyed by (seed, pixel, sample, dimension), so every sample is the
same whatever the tiling; only the order of the float sums differs.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import validate_scene
from service.scene.tiles import tile_grid
from tests.scenes import camera, scene
from worker.render import render_frame


def make_scene(tile_size, filter=None, crop=None):
    d = scene(
        [
            {"type": "box", "min": [-1, -1, -1], "max": [1, -0.8, 1], "material": {"type": "diffuse", "reflectance": 0.7}},
            {"type": "sphere", "center": [-0.35, -0.4, 0.0], "radius": 0.4, "material": {"type": "dielectric", "ior": 1.5}},
            {
                "type": "sphere",
                "center": [0.45, -0.45, 0.2],
                "radius": 0.35,
                "material": {"type": "blinn_phong", "kd": [0.5, 0.2, 0.1], "ks": 0.3, "exponent": 40},
            },
            {"type": "rectangle", "emission": [6, 5, 4], "transform": [{"scale": 0.3}, {"rotate_x": 90}, {"translate": [0, 1, 0]}]},
        ],
        lights=[{"type": "point", "position": [1, 1, 2], "intensity": 2.0}, {"type": "environment", "radiance": 0.05}],
        cam=camera((0, 0.2, 3), (0, -0.2, 0), fov=45),
        width=40,
        height=36,
        spp=12,
        max_depth=6,
        rr_depth=3,
        tile_size=tile_size,
        filter=filter or {"type": "gaussian", "sigma": 0.5, "radius": 1.5},
    )
    if crop:
        d["film"]["crop"] = crop
    return validate_scene(d)


def max_rel_diff(a, b):
    return float(np.max(np.abs(a - b) / np.maximum(np.maximum(np.abs(a), np.abs(b)), 1e-3)))


@pytest.mark.parametrize(
    "filt",
    [
        {"type": "gaussian", "sigma": 0.5, "radius": 1.5},
        {"type": "mitchell", "radius": 2.0},
        {"type": "box", "radius": 0.5},
        {"type": "tent", "radius": 1.0},
        {"type": "lanczos", "radius": 3.0},  # margin 3: the splat table's largest
    ],
)
def test_tiled_equals_untiled(filt):
    whole, _ = render_frame(make_scene(64, filt))  # one tile covers the 40x36 film
    tiled, _ = render_frame(make_scene(8, filt))  # 5x5 tiles, overlapping margins
    assert len(tile_grid(make_scene(8, filt).film)) == 25
    assert max_rel_diff(whole.rgba, tiled.rgba) < 1e-4
    np.testing.assert_allclose(whole.depth, tiled.depth, rtol=1e-5)
    np.testing.assert_allclose(whole.albedo, tiled.albedo, rtol=1e-5)


def test_tile_size_does_not_change_the_image():
    a, _ = render_frame(make_scene(12))
    b, _ = render_frame(make_scene(5))
    assert max_rel_diff(a.rgba, b.rgba) < 1e-4


def test_two_runs_are_identical():
    a, _ = render_frame(make_scene(16))
    b, _ = render_frame(make_scene(16))
    np.testing.assert_array_equal(a.rgba, b.rgba)
    np.testing.assert_array_equal(a.normal, b.normal)


def test_seed_changes_the_noise_not_the_mean():
    s = make_scene(16)
    other = s.model_copy(update={"integrator": s.integrator.model_copy(update={"seed": 99})})
    a, _ = render_frame(s)
    b, _ = render_frame(other)
    assert not np.array_equal(a.rgba, b.rgba)
    assert a.rgba[..., :3].mean() == pytest.approx(b.rgba[..., :3].mean(), rel=0.05)


def test_crop_renders_the_same_pixels():
    full, _ = render_frame(make_scene(8))
    crop, _ = render_frame(make_scene(8, crop={"x0": 10, "y0": 6, "x1": 30, "y1": 26}))
    assert crop.rgba.shape == (20, 20, 4) and (crop.x0, crop.y0) == (10, 6)
    # Inside the crop, away from its border (where the filter misses samples outside), pixels agree.
    inner = (slice(8, 24), slice(12, 28))
    np.testing.assert_allclose(crop.rgba[2:-2, 2:-2], full.rgba[inner], rtol=1e-4, atol=1e-6)
