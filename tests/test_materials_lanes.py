"""Packets whose lanes meet different microfacet materials render what single lanes do.

A scene of every new material side by side (and the classic ones between them),
rendered with the packet traversal on and off, with the lane tables off (the
gathers of c1/c2 then come from the same code as past 32
materials), without the AVX-512 builtins and with 8 lanes: the same image up to
float rounding (tests/test_path_packets.py's criterion). A lane's material must
not leak into its neighbours' BSDF parameters.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import validate_scene
from tests.scenes import camera, scene
from tests.test_path_packets import VARIANTS, assert_same_image, render_with

NEW = [
    {"type": "rough_conductor", "material": "Au", "alpha": 0.2},
    {"type": "rough_conductor", "base_color": [0.9, 0.5, 0.3], "f82_tint": [0.8, 0.9, 1.0], "alpha_u": 0.05, "alpha_v": 0.4},
    {"type": "rough_dielectric", "ior": 1.5, "roughness": 0.3},
    {"type": "thin_dielectric", "ior": 1.6, "specular_transmittance": [0.9, 0.8, 0.7]},
    {"type": "rough_plastic", "diffuse_reflectance": [0.7, 0.2, 0.1], "alpha": 0.1},
    {"type": "two_sided", "bsdf": {"type": "gltf_pbr", "base_color": [0.3, 0.6, 0.9], "metallic": 0.5, "roughness": 0.4}},
    {"type": "rough_plastic", "diffuse_reflectance": 0.5, "roughness": [0.2, 0.6], "nonlinear": True},
    {"type": "diffuse", "reflectance": [0.2, 0.7, 0.3]},
    {"type": "dielectric", "ior": 1.33},
]
# the smooth plastic's delta + smooth lobes, with a textured albedo (its nonlinear series per texel), mid-frame
NEW.insert(4, {"type": "plastic", "diffuse_reflectance": {"type": "checkerboard", "color0": [0.9, 0.3, 0.1]}, "nonlinear": True})


def microfacet_scene():
    shapes = [{"type": "box", "min": [-2, -1, -1], "max": [2, -0.8, 1], "material": {"type": "diffuse", "reflectance": 0.7}}]
    for i, m in enumerate(NEW):
        x, z = -1.6 + 0.4 * i, -0.2 + 0.25 * (i % 2)
        shapes.append({"type": "sphere", "center": [x, -0.6, z], "radius": 0.19, "material": m})
    shapes.append({"type": "rectangle", "emission": [6, 5, 4], "transform": [{"scale": 0.4}, {"rotate_x": 90}, {"translate": [0, 1, 0]}]})
    return validate_scene(
        scene(
            shapes,
            lights=[{"type": "environment", "radiance": 0.3}],
            cam=camera((0, 0.3, 2.6), (0, -0.6, 0), fov=50),
            width=48,
            height=24,
            spp=8,
            max_depth=6,
            rr_depth=3,
            tile_size=16,
        )
    )


@pytest.fixture(scope="module")
def reference():
    img = render_with(microfacet_scene())
    assert np.isfinite(img).all()
    return img


@pytest.mark.parametrize("variant", list(VARIANTS), ids=list(VARIANTS))
def test_variants_render_the_same_image(reference, variant):
    assert_same_image(reference, render_with(microfacet_scene(), **VARIANTS[variant]))
