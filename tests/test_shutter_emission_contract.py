"""What the open shutter does to keyed radiance and materials (service/scene/timeline.py: shutter_mean_radiance,
emission_problem; docs/animation.md): an emitting shape's ``emission`` or the environment's radiance keyed over a
frame's shutter is rendered as its mean there (the image is linear in it): a still lamp that flashes within the
shutter converges to the average of stills, and one dark at the frame itself emits; an emitting shape that moves
while its emission changes is refused, naming the track and the frame; a material keyed over the shutter is the
frame's (accepted, rendered with its value at frame k, bit for bit)."""

from __future__ import annotations

import numpy as np
import pytest
from farm_fixtures import api_farm  # noqa: F401

from service.scene import SceneError, validate_scene
from service.scene.timeline import scene_at, shutter_mean_radiance
from tests.motion_stills import FRAME, block_error
from tests.test_motion_emitters import DISK, average_of_stills, over_a_floor, render_at
from worker.render import render_frame
from worker.scene_compile import compile_scene


def lamp(emission_keys: list, spp: int = 4, shutter=(-0.5, 0.5), moving: bool = True, size: int = 16) -> dict:
    """`over_a_floor`'s disk lamp (sliding, or held at its frame-2 place), its emission keyed by ``emission_keys``
    [(frame, rgb)], linear."""
    d = over_a_floor(DISK, spp, shutter, size=size)
    if not moving:
        d["animation"]["tracks"] = []
        d["shapes"][0] = {**DISK, "transform": [{"translate": [0, 0, 0.7]}]}
    keys = [{"frame": f, "value": v} for f, v in emission_keys]
    d["animation"]["tracks"].append({"target": "shapes[0].emission", "keys": keys})
    return d


# dark at the frame and at the shutter's ends, an orange flash between the open and the frame
FLASH = [(1.5, [0, 0, 0]), (1.75, [20, 9, 3]), (2.0, [0, 0, 0])]


def test_a_still_lamp_that_flashes_within_the_shutter_is_its_mean():
    scene = scene_at(validate_scene(lamp(FLASH, moving=False)), FRAME)
    assert scene.shapes[0].emission == (0.0, 0.0, 0.0)  # the frame's value: dark
    # the triangle's area over the unit shutter: a quarter of its peak (the trapezoid rule is exact on its kinks)
    np.testing.assert_allclose(compile_scene(scene).emissions[0, :3], [5.0, 2.25, 0.75], rtol=1e-6)
    stills = average_of_stills(lamp(FLASH, 16, shutter=(0.0, 0.0), moving=False, size=32))
    blur = render_at(lamp(FLASH, 64, moving=False, size=32))
    assert abs(blur[..., :3].mean() / stills[..., :3].mean() - 1) < 0.03, (blur[..., :3].mean(), stills[..., :3].mean())
    assert block_error(blur, stills, 8) < 0.05 * stills[..., :3].mean()


def test_a_moving_lamp_whose_emission_changes_within_the_shutter_is_refused():
    with pytest.raises(SceneError) as e:
        validate_scene(lamp(FLASH))
    want = "animation.tracks[1]: shapes[0].emission changes while the shutter is open at frame 2, while the shape moves"
    assert any(m.startswith(want) for m in e.value.messages), e.value.messages
    validate_scene(lamp(FLASH, shutter=(0.0, 0.0)))  # a closed shutter takes the frame's value, as a still
    validate_scene(lamp(FLASH, moving=False))  # a still lamp: its mean
    # the same flash over frame 3's shutter only (frame 2's holds it dark): refused at frame 3
    with pytest.raises(SceneError, match=r"shapes\[0\].emission changes while the shutter is open at frame 3"):
        validate_scene(lamp([(f + 1, v) for f, v in FLASH]))


def test_an_environment_keyed_over_the_shutter_is_its_mean():
    d = over_a_floor(DISK, 4, size=16)
    d["lights"] = [{"type": "environment", "radiance": [0.2, 0.2, 0.2]}]
    keys = [{"frame": 1.5, "value": [0.1, 0.1, 0.1]}, {"frame": 2.5, "value": [0.5, 0.4, 0.3]}]
    d["animation"]["tracks"].append({"target": "lights[0].radiance", "keys": keys})
    d["animation"]["tracks"].append({"target": "lights[0].scale", "keys": [{"frame": 2.0, "value": 1.0}, {"frame": 2.5, "value": 0.5}]})
    scene = scene_at(validate_scene(d), FRAME)
    np.testing.assert_allclose([*scene.lights[0].radiance, scene.lights[0].scale], [0.3, 0.25, 0.2, 1.0])  # the frame's
    mean = shutter_mean_radiance(scene).lights[0]  # linear radiance: the frame's; the scale 1, then 1 → 0.5: 0.875
    np.testing.assert_allclose([*mean.radiance, mean.scale], [0.3, 0.25, 0.2, 0.875], rtol=1e-12)
    closed = {**d, "camera": {**d["camera"], "shutter": {"open": 0.0, "close": 0.0}}}
    assert shutter_mean_radiance(scene_at(validate_scene(closed), FRAME)).lights[0].scale == 1.0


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


def test_a_moving_lamp_whose_emission_changes_within_the_shutter_is_a_422_over_http(api_farm):  # noqa: F811
    """The API refuses the moving lamp's flash (the test above) with a 422 naming the emission's track and the frame;
    the same lamp held still is accepted (201): its flash is rendered as its mean."""
    import httpx

    with httpx.Client(base_url=api_farm.url, timeout=30) as http:
        r = http.post("/v1/jobs", json=lamp(FLASH))
        assert r.status_code == 422, r.text
        want = "animation.tracks[1]: shapes[0].emission changes while the shutter is open at frame 2, while the shape moves"
        assert any(e.startswith(want) for e in r.json()["errors"]), r.json()
        r = http.post("/v1/jobs", json=lamp(FLASH, moving=False))
    assert r.status_code == 201, r.text
