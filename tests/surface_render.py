"""A tiny in-process render of one shape, and the pixels a flat square in the z = 0 plane must cover."""

from __future__ import annotations

import math

import numpy as np

from service.scene import validate_scene
from tests.scenes import camera, scene

SIZE, FOV, DIST = 24, 40.0, 3.0


def render_alpha(shape: dict, cam=None) -> np.ndarray:
    """The alpha (coverage) of ``shape`` under a white environment, SIZE² pixels, 4 spp."""
    from worker.render import render_frame

    d = scene([shape], lights=[{"type": "environment", "radiance": 1.0}], width=SIZE, height=SIZE, spp=4, max_depth=2, tile_size=SIZE)
    d["camera"] = cam or camera((0, 0, DIST), (0, 0, 0), fov=FOV)
    image, _ = render_frame(validate_scene(d))
    return image.rgba[..., 3].astype(np.float64)


def pixel_plane_xy() -> tuple[np.ndarray, np.ndarray, float]:
    """(x, y) at z = 0 of each pixel centre's ray for the default camera (row 0 at the top), and a pixel's width there."""
    t = DIST * math.tan(math.radians(FOV) / 2.0)
    c = (np.arange(SIZE) + 0.5) / SIZE * 2.0 - 1.0
    x, y = np.meshgrid(c * t, -c * t)
    return x, y, 2.0 * t / SIZE


def assert_covers_square(alpha: np.ndarray, half: float) -> None:
    """Pixels well inside the square |x|, |y| < half are covered, pixels well outside are not."""
    x, y, px = pixel_plane_xy()
    inside = (np.abs(x) < half - px) & (np.abs(y) < half - px)
    outside = (np.abs(x) > half + px) | (np.abs(y) > half + px)
    assert inside.sum() > 20 and outside.sum() > 20
    assert np.all(alpha[inside] > 0.99), alpha
    assert np.all(alpha[outside] < 0.01), alpha
