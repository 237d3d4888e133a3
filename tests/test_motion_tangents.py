"""A moving triangle's normal-map tangents at the sample's time (kernels/scene/scene_data.cl: motion_turn_tangent,
read by kernels/scene/surface_maps.cl: surface_uv_tangent).

A rectangle facing an orthographic camera turns 90° in its own plane (about the view axis) over the shutter
[-1, 0]: its geometric and interpolated normals hold still, only its uv tangent turns. A constant normal map tilts
the shading normal 40° toward +u, and a directional light comes from the side, so each sample's radiance is
rho / pi E max(0, n(t) . l) with n(t) the tilt turned to the sample's time: the image's mean is that closed form
averaged over the shutter (numpy), not the frame's tangent's value (the frame's orientation, at the close).
"""

from __future__ import annotations

import math

import numpy as np

from service.scene import validate_scene
from service.scene.timeline import scene_at
from worker.render import render_frame

FRAME, RHO, E, TILT, LIGHT, TURN = 2, 0.5, 2.0, 40.0, 50.0, 90.0


def quat_z(degrees: float) -> list[float]:
    h = math.radians(degrees) / 2
    return [0.0, 0.0, math.sin(h), math.cos(h)]


def turning_plane(spp: int, shutter=(-1.0, 0.0), steps: int | None = None) -> dict:
    a = math.radians(TILT)
    normal_map = [(math.sin(a) + 1) / 2, 0.5, (math.cos(a) + 1) / 2]  # tangent space: tilted toward +u
    material = {"type": "diffuse", "reflectance": RHO, "normal_map": {"type": "checkerboard", "color0": normal_map, "color1": normal_map}}
    light = math.radians(LIGHT)
    cam_shutter: dict = {"open": shutter[0], "close": shutter[1]}
    if steps is not None:
        cam_shutter["steps"] = steps
    return {
        "camera": {"type": "orthographic", "eye": [0, 0, 5], "target": [0, 0, 0], "film_width": 2.0, "shutter": cam_shutter},
        "film": {"width": 16, "height": 16, "tile_size": 16, "filter": {"type": "box", "radius": 0.5}},
        "integrator": {"type": "path", "spp": spp, "max_depth": 2, "seed": 3},
        # the rectangle (xy plane, +u along +x, +v along +y), scaled by its track to fill the view at every angle
        "shapes": [{"type": "rectangle", "material": material}],
        "lights": [{"type": "directional", "direction": [-math.sin(light), 0.0, -math.cos(light)], "irradiance": E}],
        "animation": {
            "start": 1,
            "end": 3,
            "tracks": [
                {
                    "target": "shapes[0].transform",
                    "keys": [{"frame": f, "value": {"rotate": quat_z(TURN * (f - FRAME)), "scale": 10.0}} for f in (1, 2, 3)],
                }
            ],
        },
    }


def radiance_at(phi_degrees: np.ndarray) -> np.ndarray:
    """rho / pi E max(0, n . l) of the mapped normal with the plane's +u turned phi about z."""
    a, light, phi = math.radians(TILT), math.radians(LIGHT), np.radians(phi_degrees)
    n = np.stack([math.sin(a) * np.cos(phi), math.sin(a) * np.sin(phi), np.full_like(phi, math.cos(a))], -1)
    to_light = np.array([math.sin(light), 0.0, math.cos(light)])
    return RHO / math.pi * E * np.maximum(n @ to_light, 0.0)


def test_a_turning_normal_mapped_plane_shades_with_its_tangents_at_each_sample_s_time():
    image, _ = render_frame(scene_at(validate_scene(turning_plane(64)), FRAME))
    got = image.rgba[..., 0].astype(np.float64)
    u = np.linspace(0.0, 1.0, 4001)
    want = radiance_at(TURN * (u - 1.0)).mean()  # the shutter [-1, 0]: the plane turns from -90° to 0°
    frame_tangent = float(radiance_at(np.array([0.0]))[0])
    # every pixel sees the same turning normal: the image's mean over 16 x 16 x 64 sample times, within its noise
    np.testing.assert_allclose(got.mean(), want, rtol=0.005)
    assert abs(frame_tangent - want) > 0.1 * want  # what the frame's tangents would give
    # the shutter closed: the frame's tangent, exactly as a still
    still, _ = render_frame(scene_at(validate_scene(turning_plane(4, shutter=(0.0, 0.0))), FRAME))
    np.testing.assert_allclose(still.rgba[..., 0], frame_tangent, rtol=2e-4)
