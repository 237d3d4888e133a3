"""What the open shutter does to keyed radiance and materials (service/scene/timeline.py: emission_problem,
docs/animation.md): an emitting shape's ``emission`` or the environment's radiance that changes while a frame's
shutter is open is refused, naming the track and the frame (it would render at the frame's value: a flash within
the shutter missed); the same tracks keyed outside the shutters are accepted; a material keyed over the shutter
is the frame's (accepted, rendered with its value at frame k, bit for bit)."""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import SceneError, validate_scene
from service.scene.timeline import scene_at
from tests.motion_stills import FRAME
from tests.test_motion_emitters import DISK, over_a_floor
from worker.render import render_frame


def lamp(emission_keys: list, shutter=(-0.5, 0.5), interpolation: str = "linear") -> dict:
    """`over_a_floor`'s sliding disk lamp, its emission keyed by ``emission_keys`` [(frame, rgb)]."""
    d = over_a_floor(DISK, 4, shutter, size=16)
    keys = [{"frame": f, "value": v} for f, v in emission_keys]
    d["animation"]["tracks"].append({"target": "shapes[0].emission", "interpolation": interpolation, "keys": keys})
    return d


FLASH = [(1.8, [5, 5, 5]), (2.1, [20, 12, 5]), (2.4, [5, 5, 5])]


def test_an_emission_that_changes_while_the_shutter_is_open_is_refused():
    with pytest.raises(SceneError) as e:
        validate_scene(lamp(FLASH))
    want = "animation.tracks[1]: shapes[0].emission changes while the shutter is open at frame 2"
    assert any(m.startswith(want) for m in e.value.messages), e.value.messages
    # a flash over frame 3's shutter only: refused at frame 3
    late = [(f + 1, v) for f, v in FLASH]
    with pytest.raises(SceneError, match=r"shapes\[0\].emission changes while the shutter is open at frame 3"):
        validate_scene(lamp(late))


def test_the_same_emission_keyed_outside_the_shutters_is_accepted():
    validate_scene(lamp(FLASH, shutter=(0.0, 0.0)))  # a closed shutter takes the frame's value, as a still
    # a step at frame 2.5 falls between frame 2's shutter [1.75, 2.25] and frame 3's [2.75, 3.25]
    switch = [(1, [5, 5, 5]), (2.5, [9, 3, 1])]
    scene = validate_scene(lamp(switch, shutter=(-0.25, 0.25), interpolation="step"))
    assert scene_at(scene, 3).shapes[0].emission == (9.0, 3.0, 1.0)
    # the same step inside frame 3's shutter is refused
    with pytest.raises(SceneError, match=r"at frame 3 \(an emitting shape's"):
        validate_scene(lamp([(1, [5, 5, 5]), (2.9, [9, 3, 1])], shutter=(-0.25, 0.25), interpolation="step"))


def test_an_environment_keyed_over_the_shutter_is_refused():
    d = over_a_floor(DISK, 4, size=16)
    d["lights"] = [{"type": "environment", "radiance": [0.2, 0.2, 0.2]}]
    keys = [{"frame": 1, "value": [0.1, 0.1, 0.1]}, {"frame": 3, "value": [0.5, 0.4, 0.3]}]
    d["animation"]["tracks"].append({"target": "lights[0].radiance", "keys": keys})
    with pytest.raises(SceneError, match=r"animation.tracks\[1\]: lights\[0\].radiance changes while the shutter is open at frame 1"):
        validate_scene(d)
    d["animation"]["tracks"][1] = {"target": "lights[0].scale", "keys": [{"frame": 2.2, "value": 1.0}, {"frame": 2.3, "value": 0.5}]}
    with pytest.raises(SceneError, match=r"lights\[0\].scale changes while the shutter is open at frame 2"):
        validate_scene(d)


def test_a_material_keyed_over_the_shutter_is_the_frames():
    d = over_a_floor(DISK, 4, size=16)
    d["materials"] = {"floor": {"type": "diffuse", "reflectance": 0.8}}
    d["shapes"][1]["material"] = "floor"
    keyed = {**d, "animation": {**d["animation"], "tracks": [*d["animation"]["tracks"]]}}
    keyed["animation"]["tracks"].append(
        {"target": "materials.floor.reflectance", "keys": [{"frame": 1, "value": [0.2, 0.2, 0.2]}, {"frame": 3, "value": [1.0, 0.6, 0.2]}]}
    )
    d["materials"]["floor"]["reflectance"] = [0.6, 0.4, 0.2]  # the track's value at frame 2
    blur = render_frame(scene_at(validate_scene(keyed), FRAME))[0].rgba
    at_frame = render_frame(scene_at(validate_scene(d), FRAME))[0].rgba
    assert np.array_equal(blur, at_frame)
