"""A camera with K keys over the shutter (worker/motion_blur.py: camera_motion, camera_steps;
kernels/camera/camera_motion.cl).

* The default number of keys follows the camera's own curvature: 2 for straight-line tracks (and then the
  two-step camera's bits: tests/test_motion_blur.py's pans keep theirs), about 11 θ + 1 for a pan of θ
  radians, the cap for a half turn; ``camera.shutter.steps`` overrides it; a camera that swings out and back
  within the shutter moves; a still camera has no keys.
* A camera panning 60° over the shutter (its target on a circle around the eye) converges to the average of
  stills at evenly spaced times with its default keys, where two keys (the chord: the gaze's lerp, whose angle
  runs fast mid-shutter) stay off by several times more.
* Tiled == untiled with K keys (each sample's time is its own).
"""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import validate_scene
from service.scene.timeline import scene_at, scene_at_time
from tests.image_blocks import blocks
from worker.motion_blur import CHORD_TOLERANCE, camera_motion
from worker.render import render_frame

FRAME = 2


def panning(spp: int, degrees: float = 60.0, steps: int | None = None, tile: int = 32, seed: int = 5) -> dict:
    """The camera at the origin turns its gaze about y at a steady ``degrees`` per frame (its target on a circle of
    radius 4: catmull_rom keys every 1/8 frame, frames 1-3), past three glowing spheres in the dark (no other
    light: a pixel's value is the time a sphere is seen there, whose only noise is the samples' times and film
    positions); the shutter [-0.5, 0.5] of frame 2 sees ``degrees`` of the pan, centred on -z."""
    shutter: dict = {"open": -0.5, "close": 0.5}
    if steps is not None:
        shutter["steps"] = steps
    spheres = ((-35, 0.7, [0.9, 0.3, 0.1]), (0, 0.0, [0.9, 0.9, 0.9]), (25, -0.7, [0.2, 0.4, 0.9]))
    ring = [
        {
            "type": "sphere",
            "center": [3.0 * np.sin(np.radians(a)), y, -3.0 * np.cos(np.radians(a))],
            "radius": 0.4,
            "emission": colour,
        }
        for a, y, colour in spheres
    ]

    def target(f: float) -> list[float]:
        a = np.radians(degrees * (f - FRAME))
        return [float(4 * np.sin(a)), 0.0, float(-4 * np.cos(a))]

    keys = [{"frame": f, "value": target(f)} for f in np.arange(1.0, 3.0001, 0.125).tolist()]
    return {
        "camera": {"eye": [0, 0, 0], "target": [0, 0, -4], "fov": 40, "shutter": shutter},
        "film": {"width": 32, "height": 32, "tile_size": tile, "filter": {"type": "box", "radius": 0.5}},
        "integrator": {"type": "path", "spp": spp, "max_depth": 1, "seed": seed},
        "shapes": ring,
        "animation": {"start": 1, "end": 3, "tracks": [{"target": "camera.target", "interpolation": "catmull_rom", "keys": keys}]},
    }


def keys_of(d: dict) -> int:
    return int(camera_motion(scene_at(validate_scene(d), FRAME))["moving"])


def render(d: dict) -> np.ndarray:
    image, _ = render_frame(scene_at(validate_scene(d), FRAME))
    return image.rgba.astype(np.float64)


def stills_average(d: dict, n: int = 48) -> np.ndarray:
    scene = validate_scene(d)
    out = []
    for j in range(n):
        t = FRAME - 0.5 + (j + 0.5) / n
        still = scene_at_time(scene, t).model_copy(update={"animation": None})
        cam = still.camera.model_copy(update={"shutter": None})
        still = still.model_copy(update={"camera": cam, "integrator": still.integrator.model_copy(update={"seed": 100 + j})})
        out.append(render_frame(still)[0].rgba.astype(np.float64))
    return np.mean(out, axis=0)


def chord_angle_error(d: dict, k: int) -> float:
    """Brute force: the largest angle (radians) between the gaze of the stills over the shutter and the gaze of the
    piecewise-linear look-at inputs through k keys."""
    scene = validate_scene(d)

    def gaze_inputs(u: float) -> tuple[np.ndarray, np.ndarray]:
        cam = scene_at_time(scene, FRAME - 0.5 + u).camera
        return np.asarray(cam.eye, np.float64), np.asarray(cam.target, np.float64)

    keys = [gaze_inputs(u) for u in np.linspace(0, 1, k)]
    worst = 0.0
    for u in np.linspace(0, 1, 241):
        j = min(int(u * (k - 1)), k - 2)
        f = u * (k - 1) - j
        eye, target = (keys[j][q] + f * (keys[j + 1][q] - keys[j][q]) for q in (0, 1))
        e, t = gaze_inputs(u)
        a, b = (target - eye) / np.linalg.norm(target - eye), (t - e) / np.linalg.norm(t - e)
        worst = max(worst, float(np.arccos(np.clip(a @ b, -1, 1))))
    return worst


def test_the_default_keys_follow_the_camera_s_curvature():
    k = keys_of(panning(4))
    assert 11 <= k <= 14, k  # ~11 θ + 1 for θ = 60°
    assert chord_angle_error(panning(4), k) <= CHORD_TOLERANCE
    assert chord_angle_error(panning(4), 2) > 10 * CHORD_TOLERANCE
    assert keys_of(panning(4, degrees=150)) == 16  # the cap (a half turn: the chord through the eye, refused)
    assert keys_of(panning(4, steps=5)) == 5  # camera.shutter.steps overrides
    line = panning(4)
    line["animation"]["tracks"] = [
        {"target": "camera.eye", "keys": [{"frame": 1, "value": [-1, 0, 0]}, {"frame": 3, "value": [1, 0.2, 0]}]},
        {"target": "camera.target", "keys": [{"frame": 1, "value": [-2, 0, -4]}, {"frame": 3, "value": [2, 0, -4]}]},
        {"target": "camera.fov", "keys": [{"frame": 1, "value": 30}, {"frame": 3, "value": 50}]},
    ]
    assert keys_of(line) == 2  # straight lines (the field of view's half-angle bends a little: within tolerance)
    swing = panning(4)  # out and back within the shutter: the same camera at its open and close
    swing["animation"]["tracks"][0].update(
        interpolation="linear", keys=[{"frame": f, "value": [x, 0, -4]} for f, x in ((1, 0.0), (2, 1.0), (3, 0.0))]
    )
    swing["camera"]["shutter"].update(open=-1.0, close=1.0)
    assert keys_of(swing) > 2
    held = panning(4)
    held["animation"]["tracks"][0]["keys"] = [{"frame": 1, "value": [0, 0, -4]}, {"frame": 3, "value": [0, 0, -4]}]
    assert keys_of(held) == 0  # still: the kernels' static camera path


def test_a_60_degree_pan_converges_to_the_average_of_stills():
    ref = stills_average(panning(64), n=64)
    errors = {k: np.abs(blocks(render(panning(1024, steps=k))[..., :3], 8) - blocks(ref[..., :3], 8)).mean() for k in (2, None)}
    # two keys follow the chord (the gaze's lerp runs ~15 % fast mid-shutter and slow at the ends: the streaks'
    # brightness is off by as much), the default keys (13) the arc, down to the noise (measured: 0.0047-0.0049
    # against 0.0006-0.0007)
    assert errors[None] < 0.3 * errors[2], errors


@pytest.mark.parametrize(
    "camera",
    [{}, {"type": "thin_lens", "aperture_radius": 0.05, "focus_distance": 3.0}, {"type": "orthographic", "film_height": 4.0}],
    ids=["pinhole", "thin lens", "orthographic"],
)
def test_k_camera_keys_are_the_same_tiled_and_untiled(camera):
    d, tiled = panning(8), panning(8, tile=8)
    for x in (d, tiled):
        x["camera"].update(camera)
        if camera.get("type") == "orthographic":
            del x["camera"]["fov"]
    assert keys_of(d) > 2
    image = render(d)
    assert np.array_equal(image, render(tiled))
    assert image[..., 3].mean() > 0.05 and image[..., :3].max() > 0.1  # the spheres' streaks are in the frame
