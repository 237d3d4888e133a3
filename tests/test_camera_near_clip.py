"""Camera rays start on the near plane, as Mitsuba's sensors' near_clip (ray.o += d near_clip / d_z).

A dim emitting wall 1.9 units in front of the camera hides a bright one at 5. With the near plane at 1.8 every
pixel sees the dim wall; at 2.0 every pixel sees the bright one, corners included: the clip is a plane (depth
along the view), not a sphere, so the corner rays of a 90° view, which meet the dim wall 1.9 / cos θ > 2 units
away, are cut too. Found by bench/scene_fuzz.py (docs/fuzz-references.md): the importer carried Mitsuba's
near_clip into `camera.near` but the kernels never clipped, so scenes with a near plane inside them were 5-80 %
off Mitsuba's renders. The depth AOV stays the distance along the view from the camera.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import validate_scene
from tests.scenes import scene
from worker.render import render_frame

CAMERAS = {
    "perspective": {"type": "perspective", "fov": 90.0},
    "thin_lens": {"type": "thin_lens", "fov": 90.0, "aperture_radius": 0.05, "focus_distance": 5.0},
    "orthographic": {"type": "orthographic", "film_width": 3.0},
}


def wall(z: float, half: float, emission: float) -> dict:
    """A square facing +z (toward the camera) at depth z, emitting."""
    return {"type": "quad", "vertices": [[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]], "emission": emission}


def render(kind: str, near: float):
    cam = {"eye": [0, 0, 0], "target": [0, 0, -1], "up": [0, 1, 0], "near": near} | CAMERAS[kind]
    d = scene([wall(-1.9, 10.0, 0.25), wall(-5.0, 40.0, 1.0)], cam=cam, width=16, height=16, spp=2, max_depth=1)
    image, _ = render_frame(validate_scene(d))
    return image


@pytest.mark.parametrize("kind", list(CAMERAS))
def test_the_near_plane_cuts_away_what_lies_before_it(kind):
    before, beyond = render(kind, 1.8), render(kind, 2.0)
    np.testing.assert_allclose(before.rgba[..., :3], 0.25, rtol=1e-5)
    np.testing.assert_allclose(beyond.rgba[..., :3], 1.0, rtol=1e-5)  # corners too: a plane, not a sphere
    np.testing.assert_allclose(before.depth[8, 8], 1.9, rtol=1e-4)
    np.testing.assert_allclose(beyond.depth[8, 8], 5.0, rtol=1e-4)
