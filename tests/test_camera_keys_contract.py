"""The contract checks the camera keys the worker renders (service/scene/shutter_keys.py: camera_keys, shared by
service/scene/timeline.py: shutter_problems and worker/motion_blur.py: camera_motion).

* A pan of half a turn over the shutter is accepted (its 16 keys follow the arc; the chord of its two ends passes
  through the eye) and renders as the average of stills at evenly spaced times, closer than three keys (the
  chords of quarter turns) do; the same pan with ``camera.shutter.steps`` 2 is refused naming camera.shutter and
  the frame, as is a key in between that is not a valid camera (over HTTP: tests/test_animation.py).
* A frame between a sequence's steps (outside the contract's loop) is checked by ``scene_at`` when evaluated.
* The worker's guard, reached only by a scene that bypassed validation: a degenerate key in between, or a chord
  through a degenerate camera, makes the camera take the shutter's two ends (and say why in the log).
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

from service.scene import SceneError, validate_scene
from service.scene.shutter_keys import camera_inputs, camera_keys
from service.scene.timeline import scene_at
from tests.image_blocks import blocks
from tests.test_camera_motion_steps import FRAME, panning, stills_average
from worker.motion_blur import camera_motion
from worker.render import render_frame


def with_steps(scene, steps: int | None, **shutter):
    """The validated ``scene`` with its shutter changed, not validated again (what a scene that bypassed the
    contract would hold)."""
    changed = scene.camera.shutter.model_copy(update={"steps": steps, **shutter})
    return scene.model_copy(update={"camera": scene.camera.model_copy(update={"shutter": changed})})


def through_the_eye(steps: int = 5) -> dict:
    """The camera at the origin whose target slides along the line x = -z through the eye, at the eye at frame 1.75:
    with 5 keys over frame 2's shutter [1.5, 2.5] the second key is that camera (eye = target)."""
    d = panning(2, steps=steps)
    d["animation"]["tracks"][0] = {
        "target": "camera.target",
        "keys": [{"frame": 1, "value": [-3.0, 0.0, 3.0]}, {"frame": 3, "value": [5.0, 0.0, -5.0]}],
    }
    return d


def test_a_half_turn_pan_is_accepted_and_renders_as_the_average_of_stills():
    scene = validate_scene(panning(256, degrees=180))  # accepted: its keys follow the arc
    frame = scene_at(scene, FRAME)
    assert len(camera_keys(frame).cameras) == 16 == int(camera_motion(frame)["moving"])
    ref = blocks(stills_average(panning(2, degrees=180), n=48)[..., :3], 8)

    def error(steps: int | None) -> float:
        image = render_frame(frame if steps is None else with_steps(frame, steps))[0].rgba.astype(np.float64)
        return float(np.abs(blocks(image[..., :3], 8) - ref).mean())

    default, three = error(None), error(3)
    # measured: 0.0011-0.0012 (the noise of 256 spp) against a signal of 0.046, three keys 0.0064
    assert default < 0.1 * ref.mean(), (default, ref.mean())
    assert default < 0.5 * three, (default, three)


@pytest.mark.parametrize(
    "scene,needle",
    [
        (panning(4, degrees=180, steps=2), "camera.shutter: at frame 2 the camera's eye passes through its target"),
        (panning(4, degrees=360, steps=3), "camera.shutter: at frame 1 the camera's eye passes through its target"),
        (through_the_eye(), "camera.shutter: at frame 2 the camera at time 1.75 (while the shutter is open) is not valid"),
    ],
    ids=["half turn, two keys", "full turn, three keys", "a key with its eye on its target"],
)
def test_keys_whose_chords_pass_through_a_degenerate_camera_are_refused(scene, needle):
    with pytest.raises(SceneError) as e:
        validate_scene(scene)
    assert any(m.startswith(needle) for m in e.value.messages), e.value.messages


def test_the_worker_guard_takes_the_two_ends_for_a_scene_that_bypassed_validation(caplog):
    """A degenerate middle key (forced past the contract): the camera's chord from open to close, as the two-key
    camera had; the frame renders (finite), and the log says why."""
    d = through_the_eye(steps=5)
    d["camera"]["shutter"].update(open=0.0, close=0.0)  # valid while closed
    closed = validate_scene(d)
    frame = with_steps(scene_at(closed, FRAME), 5, open=-0.5, close=0.5)  # (scene_at would refuse it: the contract's check)
    assert frame.animation is not None and closed.animation is not None
    frame = frame.model_copy(update={"animation": frame.animation.model_copy(update={"tracks": closed.animation.tracks})})
    picked = camera_keys(frame)
    assert picked.problem and "not valid" in picked.problem and not picked.cameras
    with caplog.at_level(logging.WARNING, logger="worker.motion_blur"):
        motion = camera_motion(frame)
    assert "the camera takes the shutter's two ends" in caplog.text
    aspect = frame.film.width / frame.film.height
    ends = [scene_at(closed, FRAME).camera.model_copy(update={"target": t}) for t in ((-1.0, 0.0, 1.0), (3.0, 0.0, -3.0))]
    assert int(motion["moving"]) == 2
    np.testing.assert_allclose(motion["keys"], np.concatenate([camera_inputs(c, aspect) for c in ends]), rtol=1e-6, atol=1e-6)
    # a chord through the eye between valid keys (a half turn with two keys) takes the two ends too
    half = with_steps(scene_at(validate_scene(panning(2, degrees=180)), FRAME), 2)
    assert camera_keys(half).problem and int(camera_motion(half)["moving"]) == 2
    image = render_frame(frame)[0].rgba
    assert np.isfinite(image).all()


def test_a_frame_between_the_steps_is_checked_when_it_is_evaluated():
    """The contract checks the frames a sequence renders (every second one here); ``scene_at`` checks the keys of
    any other frame it is asked for (clfarm render --frame K), naming camera.shutter and the frame."""
    d = through_the_eye()
    d["animation"].update(start=1, end=3, step=2)  # frames 1 and 3: the eye reaches the target in frame 2's shutter
    scene = validate_scene(d)
    for frame in (1, 3):
        assert not camera_keys(scene_at(scene, frame)).problem
    with pytest.raises(SceneError) as e:
        scene_at(scene, FRAME)
    assert e.value.messages[0].startswith("camera.shutter: at frame 2 the camera at time 1.75"), e.value.messages
