"""Point, spot and directional lights whose keyed state changes while the shutter is open (worker/light_keys.py,
kernels/lights/light.cl: light_moving_point_light): intensity and colour, a spot's angles, a directional light's
direction and irradiance, taken at the sample's time from the frame's K steps, linear between them.

* A point light that flashes (dark at the frame itself: picked for its mean power), a spot whose cone widens and
  fades, and a sun that swings and brightens, over a floor with a box's shadow, converge to the average of stills;
  the frame's own state is far off.
* tiled == untiled.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import validate_scene
from service.scene.timeline import scene_at
from tests.motion_stills import FRAME, block_error
from tests.test_motion_emitters import average_of_stills, over_a_floor, render_at
from worker.light_motion import PRIM_FLAG_MOVING
from worker.scene_compile import compile_scene

BOX = {"type": "box", "min": [-0.15, -0.15, 0.0], "max": [0.15, 0.15, 0.3], "material": {"type": "diffuse", "reflectance": 0.5}}


def ramp(target: str, a, b) -> dict:
    """A linear track on ``target`` from ``a`` at frame FRAME's shutter open to ``b`` at its close."""
    return {"target": target, "keys": [{"frame": FRAME - 0.5, "value": a}, {"frame": FRAME + 0.5, "value": b}]}


def keyed_lights(kind: str, spp: int, shutter=(-0.5, 0.5), tile: int = 32, steps: int | None = 9) -> dict:
    """A still box on a floor, lit by lights whose tracks change within frame FRAME's shutter (linear keys on its
    steps, so K = 9 follows them exactly): ``kind`` "point" (a steady point light, and one that flashes orange
    between the shutter's open and the frame, dark at both), "spot" (its cutoff 15° → 60°, beam ¾ of it, fading
    1 → 0.3), "directional" (its direction swinging 60° across the box, its irradiance 0.4 → 1.6)."""
    d = over_a_floor(BOX, spp, shutter, tile)
    if steps:
        d["camera"]["shutter"]["steps"] = steps
    if kind == "point":
        d["lights"] = [
            {"type": "point", "position": [-0.7, 0.2, 0.9], "intensity": 0.4},
            {"type": "point", "position": [0.6, 0.3, 0.6], "intensity": 0.0},
        ]
        flash = [(1.5, [0, 0, 0]), (1.75, [4.0, 1.5, 0.3]), (2.0, [0, 0, 0]), (2.5, [0, 0, 0])]
        tracks = [{"target": "lights[1].intensity", "keys": [{"frame": f, "value": v} for f, v in flash]}]
    elif kind == "spot":
        d["lights"] = [{"type": "spot", "position": [0.4, -0.3, 1.0], "target": [0.1, 0.0, 0.0], "intensity": 1.0}]
        tracks = [ramp("lights[0].cutoff_angle", 15.0, 60.0), ramp("lights[0].intensity", [1.5, 1.5, 1.5], [0.45, 0.3, 0.3])]
    else:
        d["lights"] = [{"type": "directional", "direction": [0.6, 0.2, -1.0], "irradiance": 1.0}]
        tracks = [ramp("lights[0].direction", [0.6, 0.2, -1.0], [-0.6, 0.2, -1.0])]
        tracks.append(ramp("lights[0].irradiance", [0.4] * 3, [1.6, 1.2, 1.0]))
    d["animation"]["tracks"] = tracks
    return d


@pytest.mark.parametrize("kind", ["point", "spot", "directional"])
def test_a_keyed_light_state_is_blurred_as_the_average_of_stills(kind):
    cs = compile_scene(scene_at(validate_scene(keyed_lights(kind, 4)), FRAME))
    moving = (cs.lights[:, 0, 2].astype(np.int64) & PRIM_FLAG_MOVING) != 0
    assert moving.sum() == 1 and len(cs.light_motion) == 9 * 3  # one light keyed, 3 rows at each of the 9 steps
    assert cs.lights[moving, 0, 3][0] > 0  # (the flash, dark at the frame, is picked for its mean power)
    stills = average_of_stills(keyed_lights(kind, 16, shutter=(0.0, 0.0)))
    blur = render_at(keyed_lights(kind, 64))
    sharp = render_at(keyed_lights(kind, 64, shutter=(0.0, 0.0)))  # the frame's state
    err, err_sharp = block_error(blur, stills, 8), block_error(sharp, stills, 8)
    # measured: point 0.0005 against the frame's state's 0.032, spot 0.0001 against 0.0042, directional 0.0006
    # against 0.010 (docs/animation.md, keyed point, spot and directional lights)
    assert err < 0.2 * err_sharp, (err, err_sharp)
    assert abs(blur[..., :3].mean() / stills[..., :3].mean() - 1) < 0.03, (blur[..., :3].mean(), stills[..., :3].mean())


def test_a_keyed_light_state_is_the_same_tiled_and_untiled():
    for kind in ("point", "spot", "directional"):
        assert np.array_equal(render_at(keyed_lights(kind, 4)), render_at(keyed_lights(kind, 4, tile=8))), kind


def on_a_quarter_circle(spp: int, shutter=(-0.5, 0.5), steps: int | None = None) -> dict:
    """A point light going a quarter circle of radius 0.8 about the box during frame FRAME's shutter (Catmull-Rom
    through 9 keys on the arc), nothing else moving, the step choice left to the scene unless ``steps``."""
    d = keyed_lights("point", spp, shutter, steps=steps)
    d["lights"] = [{"type": "point", "position": [0.8, 0.0, 0.6], "intensity": 0.8}]
    angles = np.linspace(-0.25, 1.25, 13) * np.pi / 2  # keys from before the open to after the close
    keys = [{"frame": 1.5 + a / (np.pi / 2), "value": [0.8 * np.cos(a), 0.8 * np.sin(a), 0.6]} for a in angles]
    d["animation"]["tracks"] = [{"target": "lights[0].position", "interpolation": "catmull_rom", "keys": keys}]
    return d


def test_a_light_on_a_curved_track_gets_its_own_steps():
    from worker.motion_blur import light_steps

    scene = scene_at(validate_scene(on_a_quarter_circle(4)), FRAME)
    cs = compile_scene(scene)
    k = len(cs.light_motion) // 3
    # about 1 + sqrt(0.31 r / (1e-3 size)): r = 0.8 over a 6 × 6 floor
    assert 5 <= k <= 9 and k == light_steps(scene, cs.triangles), k
    linear = keyed_lights("spot", 4, steps=None)  # (its cone's angle and its intensity linear: the chord is exact)
    assert light_steps(scene_at(validate_scene(linear), FRAME)) == 2
    swing = keyed_lights("directional", 4, steps=None)  # (its direction linear, its unit axis turning 62°)
    assert light_steps(scene_at(validate_scene(swing), FRAME)) > 10
    stills = average_of_stills(on_a_quarter_circle(16, shutter=(0.0, 0.0)))
    blur = render_at(on_a_quarter_circle(64))
    chord = render_at(on_a_quarter_circle(64, steps=2))  # the one chord of K = 2 cuts the arc
    err, err_chord = block_error(blur, stills, 8), block_error(chord, stills, 8)  # measured: 0.0003, 0.0075
    assert err < 0.2 * err_chord, (err, err_chord)


def _state_of_each_light(scene, u, lights: list[int]) -> np.ndarray:
    """light_states' brute-force reference: each light rebuilt at each time from its tracks' values there
    (`track_values`) and its rows taken by `_state`, one light and one time at a time."""
    from service.scene.shutter_keys import shutter_times
    from service.scene.timeline import targets_of, track_values
    from worker.light_keys import POINT_ROWS, _state

    targets, _ = targets_of(scene)
    ts = shutter_times(scene, np.asarray(u, np.float64))
    fields: dict[int, list] = {i: [] for i in lights}
    for track, target in zip(scene.animation.tracks, targets, strict=True):
        if target.owner[0] == "lights" and len(target.owner) == 2 and target.owner[1] in fields:
            fields[target.owner[1]].append((target.field, track_values(track, ts)))
    out = np.zeros((len(ts), len(lights), POINT_ROWS, 4))
    for j, i in enumerate(lights):
        light = scene.lights[i]
        frame = _state(light, np.array([0.0, 0.0, 1.0]))[1, :3]
        for n in range(len(ts)):
            out[n, j] = _state(type(light).model_construct(**{**dict(light), **{f: v[n] for f, v in fields[i]}}), frame)
    return out


def test_the_lights_states_at_all_times_at_once_are_each_lights_own():
    """light_states takes every light's rows at all the times at once (worker/light_keys.py `_states`): bit for bit
    each light rebuilt at each time. Spots aimed by a target (passing through the position mid-shutter: the
    frame's axis is kept) and by a direction, a keyed and a derived beam width, point lights, a swinging sun."""
    from worker.light_keys import keyed_lights as keyed_of
    from worker.light_keys import light_states

    d = keyed_lights("point", 4)
    spot = {"type": "spot", "position": [0.0, 0.0, 1.0], "intensity": 1.0}
    d["lights"] += [
        {**spot, "target": [0.1, 0.0, 1.0]},
        {**spot, "direction": [0.0, 0.2, -1.0], "beam_width": 10.0},
        {"type": "directional", "direction": [0.6, 0.2, -1.0], "irradiance": [1.0, 0.5, 0.2], "angular_radius": 2.0},
    ]
    d["animation"]["tracks"] += [
        ramp("lights[2].target", [0.1, 0.0, 1.0], [-0.3, 0.0, 1.0]),  # on the position at u = 0.25
        ramp("lights[2].cutoff_angle", 20.0, 50.0),
        ramp("lights[3].direction", [0.0, 0.2, -1.0], [0.3, -0.2, -1.0]),
        ramp("lights[3].beam_width", 10.0, 5.0),
        ramp("lights[3].position", [0.0, 0.0, 1.0], [0.5, 0.0, 0.8]),
        ramp("lights[4].direction", [0.6, 0.2, -1.0], [-0.6, 0.2, -1.0]),
        ramp("lights[4].angular_radius", 2.0, 0.5),
        ramp("lights[0].position", [-0.7, 0.2, 0.9], [-0.2, 0.2, 0.9]),
    ]
    scene = scene_at(validate_scene(d), FRAME)
    lights = keyed_of(scene)
    assert lights == [0, 1, 2, 3, 4]
    u = np.linspace(0.0, 1.0, 33)
    states = light_states(scene, u, lights)
    assert np.array_equal(states, _state_of_each_light(scene, u, lights))
    np.testing.assert_array_equal(states[8, 2, 1, :3], [-1.0, 0.0, 0.0])  # the target on the position: the frame's (-0.1 away)


def test_an_emission_past_float32s_reach_is_refused_naming_the_field():
    """A light keyed (or set) to 1e308 under an open shutter: it became inf in the float32 light records, the
    light-selection table's probabilities NaN (the light silently gone from the image), and a light of 1e308 that
    moves under the shutter crashed compile_scene's step choice (OverflowError). Now each is a SceneError naming
    the field; 1e20, the most an emission may be, beside a moving light compiles to finite records."""
    from service.scene.errors import SceneError

    keyed = keyed_lights("point", 1)
    keyed["animation"]["tracks"] = [ramp("lights[1].intensity", [1.0] * 3, [1e308] * 3)]
    with pytest.raises(SceneError, match=r"animation\.tracks\[0\].*lights\[1\]\.intensity\[0\]: .* the most an emission may be"):
        validate_scene(keyed)
    static = keyed_lights("point", 1)
    static["lights"][0]["intensity"] = [1e308] * 3
    with pytest.raises(SceneError, match=r"lights\[0\]\.intensity\[0\]: 1e\+308 is more than"):
        validate_scene(static)
    static["lights"][0]["intensity"] = [1e20] * 3
    static["animation"]["tracks"] = [ramp("lights[1].position", [0.6, 0.3, 0.6], [0.6, 0.5, 0.6])]
    cs = compile_scene(scene_at(validate_scene(static), FRAME))
    pmf = cs.lights[:, 0, 3]
    assert np.isfinite(cs.lights).all() and abs(float(pmf.sum()) - 1.0) < 1e-5 and pmf[0] > 0.99
