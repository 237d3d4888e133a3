"""Motion blur (camera.shutter; worker/motion_blur.py, kernels/geometry/ellipsoid_intersector.cl).

* A sphere moving across the frame with the shutter open converges to the average of
  many stills at evenly spaced times over the shutter: the block error against that
  average falls as the samples grow.
* A static scene renders the same bits with the shutter open as closed; a blurred
  frame is the same tiled and untiled (each sample's time is its own).
* A camera panning and dollying with the shutter open (kernels/camera/camera_motion.cl)
  converges to the average of stills the same way, tiled == untiled.
* What cannot move yet while the shutter is open is refused, naming the field (moving meshes:
  tests/test_motion_blur_mesh.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import SceneError, validate_scene
from service.scene.timeline import scene_at, scene_at_time
from tests.image_blocks import blocks
from worker.render import render_frame

FRAME, OPEN, CLOSE = 2, -0.5, 0.5


def moving(spp: int, tile: int = 32, shutter=(OPEN, CLOSE), seed: int = 5) -> dict:
    return {
        "camera": {"eye": [0, 0, 5], "target": [0, 0, 0], "fov": 40, "shutter": {"open": shutter[0], "close": shutter[1]}},
        "film": {"width": 32, "height": 32, "tile_size": tile, "filter": {"type": "box", "radius": 0.5}},
        "integrator": {"type": "path", "spp": spp, "max_depth": 2, "seed": seed},
        "shapes": [
            {"type": "sphere", "radius": 0.5, "material": {"type": "diffuse", "reflectance": [0.8, 0.4, 0.2]}},
            {"type": "rectangle", "transform": [{"scale": 3}, {"translate": [0, 0, -1]}]},
        ],
        "lights": [{"type": "environment", "radiance": 1.0}, {"type": "point", "position": [1, 2, 3], "intensity": 6}],
        "animation": {
            "start": 1,
            "end": 3,
            "tracks": [
                {
                    "target": "shapes[0].transform",
                    "keys": [{"frame": 1, "value": {"translate": [-1.6, 0, 0]}}, {"frame": 3, "value": {"translate": [1.6, 0, 0]}}],
                }
            ],
        },
    }


def render(d: dict) -> np.ndarray:
    image, _ = render_frame(scene_at(validate_scene(d), FRAME))
    return image.rgba.astype(np.float64)


def panning(spp: int, tile: int = 32, shutter=(OPEN, CLOSE), seed: int = 5, camera: dict | None = None) -> dict:
    """The sphere holds still; the camera's eye and target slide sideways (a pan with a dolly) over frames 1-3."""
    d = moving(spp, tile, shutter, seed)
    d["camera"].update(camera or {})
    d["animation"]["tracks"] = [
        {"target": "camera.eye", "keys": [{"frame": 1, "value": [-1.2, 0, 5]}, {"frame": 3, "value": [1.2, 0.4, 4.6]}]},
        {"target": "camera.target", "keys": [{"frame": 1, "value": [-2.0, 0, 0]}, {"frame": 3, "value": [2.0, 0, 0]}]},
    ]
    return d


def stills_average(n: int = 16, spp: int = 64, scene_of=moving) -> np.ndarray:
    scene = validate_scene(scene_of(spp, shutter=(0.0, 0.0)))
    out = []
    for j in range(n):
        t = FRAME + OPEN + (j + 0.5) * (CLOSE - OPEN) / n
        still = scene_at_time(scene, t).model_copy(update={"animation": None})
        still = still.model_copy(update={"integrator": still.integrator.model_copy(update={"seed": 100 + j})})
        out.append(render_frame(still)[0].rgba.astype(np.float64))
    return np.mean(out, axis=0)


def test_converges_to_the_average_of_stills():
    ref = stills_average()
    errors = []
    for spp in (16, 256):
        blur = render(moving(spp))
        errors.append(np.abs(blocks(blur[..., :3], 8) - blocks(ref[..., :3], 8)).mean())
    sharp = render(moving(256, shutter=(0.0, 0.0)))
    sharp_error = np.abs(blocks(sharp[..., :3], 8) - blocks(ref[..., :3], 8)).mean()
    assert errors[1] < 0.6 * errors[0], errors  # falls with spp (noise: ~1/4 from 16 to 256 spp, plus the reference's)
    assert errors[1] < 0.25 * sharp_error, (errors, sharp_error)  # and it is the blur, not the sharp frame
    # the streak: the sphere covers pixels along its path that the sharp frame leaves to the wall
    assert np.abs(blur[..., 3] - ref[..., 3]).max() < 0.2


@pytest.mark.parametrize("camera", [{}, {"type": "thin_lens", "aperture_radius": 0.05, "focus_distance": 5.0}])
def test_a_moving_camera_converges_to_the_average_of_stills(camera):
    def scene_of(spp, **kw):
        return panning(spp, camera=camera, **kw)

    ref = stills_average(n=16, spp=32, scene_of=scene_of)
    errors = [np.abs(blocks(render(scene_of(spp))[..., :3], 8) - blocks(ref[..., :3], 8)).mean() for spp in (16, 256)]
    sharp = render(scene_of(256, shutter=(0.0, 0.0)))
    sharp_error = np.abs(blocks(sharp[..., :3], 8) - blocks(ref[..., :3], 8)).mean()
    assert errors[1] < 0.6 * errors[0], errors
    assert errors[1] < 0.25 * sharp_error, (errors, sharp_error)


def test_a_moving_camera_is_the_same_tiled_and_untiled():
    assert np.array_equal(render(panning(8, tile=32)), render(panning(8, tile=8)))


def test_a_static_scene_is_bit_identical_with_the_shutter_open():
    d = moving(16)
    del d["animation"]
    open_, closed = render(d), render({**d, "camera": {**d["camera"], "shutter": {"open": 0.0, "close": 0.0}}})
    assert np.array_equal(open_, closed)


def test_a_static_mesh_scene_is_bit_identical_with_the_shutter_open():
    """Triangles (an inline mesh and a box) beside a moving sphere and a panning camera's still frame: what holds
    still over the shutter keeps its bits."""
    d = moving(16)
    del d["animation"]
    d["shapes"] += [
        {
            "type": "mesh",
            "vertices": [[-1, -1, 0], [1, -1, 0], [0, 1, 0.5]],
            "indices": [[0, 1, 2]],
            "transform": [{"translate": [0.6, 0.2, 0.5]}],
        },
        {"type": "box", "transform": [{"scale": 0.3}, {"rotate_y": 30}, {"translate": [-0.8, -0.5, 0.6]}]},
    ]
    open_, closed = render(d), render({**d, "camera": {**d["camera"], "shutter": {"open": 0.0, "close": 0.0}}})
    assert np.array_equal(open_, closed)
    # an animation whose tracks leave everything still over this frame's shutter (a key held on both sides)
    held = {"target": "camera.fov", "keys": [{"frame": 1, "value": 40}, {"frame": 3, "value": 40}]}
    d["animation"] = {"start": 1, "end": 3, "tracks": [held]}
    closed_anim = {**d, "camera": {**d["camera"], "shutter": {"open": 0.0, "close": 0.0}}}
    assert np.array_equal(render(d), render(closed_anim))


def test_tiled_equals_untiled():
    assert np.array_equal(render(moving(8, tile=32)), render(moving(8, tile=8)))


@pytest.mark.parametrize(
    "change,needle",
    [
        (
            lambda d: d["animation"]["tracks"].append(  # the eye sweeps through the target mid-shutter
                {"target": "camera.eye", "keys": [{"frame": 1, "value": [-1.4, 0, 0]}, {"frame": 3, "value": [0.6, 0, 0]}]}
            ),
            "camera.shutter: at frame 2 the camera's eye passes through its target",
        ),
        (
            lambda d: d["animation"]["tracks"].append(  # the gaze turns through the up vector at frame 2.3
                {"target": "camera.target", "keys": [{"frame": 1, "value": [0, 2, 0]}, {"frame": 3, "value": [0, 2, 10 / 1.3]}]}
            ),
            "camera.shutter: at frame 2 the camera's viewing direction passes through its up vector",
        ),
    ],
)
def test_what_cannot_move_yet_is_refused(change, needle):
    d = moving(4)
    change(d)
    with pytest.raises(SceneError) as e:
        validate_scene(d)
    assert any(needle in m for m in e.value.messages), e.value.messages
