"""The contract's camera check over a whole sequence (service/scene/shutter_keys.py: frames_to_check, used by
timeline.shutter_problems): every frame's probes, K and keys evaluated at once, `camera_keys` run only at the
frames that may be refused. The decisions and messages are those of `camera_keys` at every frame (the check
before it), on varied scenes with refusals; K per frame is `camera_steps`'; the number and vector tracks' arrays
are `track_values`' bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import Scene, SceneError, shutter_keys
from service.scene.animation import Animation, Shutter
from service.scene.limits import DEFAULT_LIMITS, Limits
from service.scene.shutter_keys import PROBE_INTERVALS, camera_inputs, camera_keys, camera_steps, camera_steps_rows, frames_to_check
from service.scene.timeline import check_animation, shutter_problems, track_array, track_values
from tests.test_camera_keys_contract import through_the_eye
from tests.test_camera_motion_steps import panning

MODES = ("step", "linear", "cubic", "catmull_rom", "hermite")


def scene_of(rng: np.random.Generator, frames: int, mode: str, steps: int | None, fields=("target",), degenerate: bool = False) -> Scene:
    """A panning scene whose camera ``fields`` follow random keys under ``mode``, validated without its shutter and
    then given one (so that the contract has not run on it: refused ones too); ``degenerate``: one target key on
    the eye (the keys around it pass through it)."""
    d = panning(2)
    shutter: dict = {"open": float(rng.uniform(-0.6, 0.0)), "close": float(rng.uniform(0.1, 0.7))}
    if steps is not None:
        shutter["steps"] = steps
    tracks = []
    for field in fields:
        base = {"eye": (0.0, 0.0, 0.0), "target": (0.0, 0.0, -4.0), "up": (0.0, 1.0, 0.0)}[field]
        keys = []
        for f in range(1, frames + 1, 2):
            v = np.asarray(base) + rng.normal(0.0, 1.5 if field == "target" else 0.3, 3)
            key: dict = {"frame": f, "value": [float(c) for c in v]}
            if mode == "hermite":
                key["in_tangent"] = key["out_tangent"] = [float(c) for c in rng.normal(0.0, 1.0, 3)]
            keys.append(key)
        if degenerate and field == "target":
            keys.insert(len(keys) // 2, {**keys[len(keys) // 2], "frame": keys[len(keys) // 2]["frame"] - 0.5, "value": [0.0, 0.0, 0.0]})
        tracks.append({"target": f"camera.{field}", "interpolation": mode, "keys": keys})
    d["animation"] = {"start": 1, "end": frames, "tracks": tracks}
    d["camera"].pop("shutter", None)
    scene = Scene.model_validate(d)
    camera = scene.camera.model_copy(update={"shutter": Shutter.model_validate(shutter)})
    return scene.model_copy(update={"camera": camera})


def every_frame(scene: Scene, monkeypatch, limits: Limits = DEFAULT_LIMITS) -> list[str]:
    """shutter_problems as it was: `camera_keys` at every frame, the camera validated by its model at every end."""
    with monkeypatch.context() as m:
        m.setattr(shutter_keys, "frames_to_check", lambda *a, **k: None)
        m.setattr(shutter_keys, "ends_clear", lambda scene, ts, limits=None: np.zeros(len(ts), bool))
        return shutter_problems(scene, limits)


def every_frame_animation(scene: Scene, monkeypatch, limits: Limits) -> list[str]:
    """check_animation as it was: the camera validated by its model at every frame (and `every_frame`)."""
    with monkeypatch.context() as m:
        m.setattr(shutter_keys, "frames_to_check", lambda *a, **k: None)
        m.setattr(shutter_keys, "ends_clear", lambda scene, ts, limits=None: np.zeros(len(ts), bool))
        return check_animation(scene, limits)


CASES = [
    (mode, steps, fields, degenerate)
    for mode in MODES
    for steps, fields, degenerate in (
        (None, ("target",), False),
        (None, ("eye", "target", "up"), False),
        (2, ("target",), False),
        (None, ("target",), True),
        (5, ("eye", "target"), True),
    )
]


@pytest.mark.parametrize("mode,steps,fields,degenerate", CASES)
def test_the_sequence_check_decides_as_camera_keys_at_every_frame(mode, steps, fields, degenerate, monkeypatch):
    rng = np.random.default_rng(hash((mode, steps, fields, degenerate)) % 2**32)
    scene = scene_of(rng, 24, mode, steps, fields, degenerate)
    frames = scene.animation.frames()
    assert shutter_problems(scene) == every_frame(scene, monkeypatch)
    check = frames_to_check(scene, frames)
    assert check is not None
    for frame in frames:  # a frame left out is one camera_keys accepts
        if frame not in check:
            assert camera_keys(scene, frame).problem is None
    # K per frame as camera_steps gives it, from the same probes
    aspect = scene.film.width / scene.film.height
    u = np.linspace(0.0, 1.0, PROBE_INTERVALS + 1)
    rows = []
    for frame in frames:
        probes, _ = shutter_keys.cameras_at(scene, u, frame, check=False)
        with np.errstate(all="ignore"):
            rows.append(np.nan_to_num(np.stack([camera_inputs(c, aspect) for c in probes]), nan=0.0, posinf=0.0, neginf=0.0))
    ks, decided = camera_steps_rows(scene, np.stack(rows))
    assert decided.all()
    assert ks.tolist() == [camera_steps(scene, r) for r in rows]


def unchecked(d: dict) -> Scene:
    """The scene ``d`` validated without its shutter, then given it (the contract not run)."""
    shutter = d["camera"].pop("shutter")
    scene = Scene.model_validate(d)
    return scene.model_copy(update={"camera": scene.camera.model_copy(update={"shutter": Shutter.model_validate(shutter)})})


@pytest.mark.parametrize("case", ["through_the_eye", "half_turn_two_keys", "half_turn"])
def test_refusals_are_found_and_named_as_before(case, monkeypatch):
    """A key on the eye (through_the_eye), a chord through it (a half-turn pan with two keys): refused with the
    same message, naming the frame; the half turn with its default keys is accepted by both."""
    d = through_the_eye(5) if case == "through_the_eye" else panning(2, degrees=180, steps=2 if case == "half_turn_two_keys" else None)
    scene = unchecked(d)
    got = shutter_problems(scene)
    assert got == every_frame(scene, monkeypatch)
    assert check_animation(scene) == got
    assert bool(got) == (case != "half_turn")
    assert not got or got[0].startswith("camera.shutter: at frame 2 ")


@pytest.mark.parametrize(
    "field,value,max_coordinate",
    [
        ("target", [0.0, 0.0, 0.0], 100),  # the eye on its target at frame 5
        ("target", [0.0, 3.0, 0.0], 100),  # the gaze along the up hint
        ("up", [0.0, 0.0, 0.0], 100),  # no up hint
        ("target", [0.0, 0.0, -60.0], 50),  # beyond max_coordinate
        ("eye", [0.0, 0.0, -2e-10], 100),  # the eye moving about the origin, the target at -4: valid
    ],
)
def test_a_frame_s_camera_is_refused_as_before(field, value, max_coordinate, monkeypatch):
    """check_animation's frames (the camera taken without its model where it is clearly valid, `ends_clear`):
    a camera refused at frame 5 gets the same message as the model's, and a valid one passes."""
    d = panning(2)
    keys = [
        {"frame": f, "value": value if f == 5 else [float(np.sin(f)) * 0.5, 0.1 * f, -4.0 if field != "up" else 0.0]} for f in range(1, 10)
    ]
    if field == "up":
        keys = [{"frame": f, "value": value if f == 5 else [0.1 * f, 1.0, 0.0]} for f in range(1, 10)]
    animation = {"start": 1, "end": 9, "tracks": [{"target": f"camera.{field}", "interpolation": "catmull_rom", "keys": keys}]}
    d.pop("animation", None)
    limits = Limits(max_coordinate=max_coordinate)
    scene = unchecked(d)
    scene = scene.model_copy(update={"animation": Animation.model_validate(animation)})
    got = check_animation(scene, limits)
    assert got == every_frame_animation(scene, monkeypatch, limits)
    assert bool(got) == (field != "eye"), got
    assert not got or "at frame 5" in got[0]


@pytest.mark.parametrize("mode", MODES)
def test_track_array_is_track_values(mode):
    rng = np.random.default_rng(3)
    keys = [
        {"frame": f, "value": [float(c) for c in rng.normal(size=3)], "in_tangent": [0.5, 0.0, 1.0], "out_tangent": [0.5, 0.0, 1.0]}
        for f in (1, 3, 4, 8)
    ]
    if mode != "hermite":
        for k in keys:
            del k["in_tangent"], k["out_tangent"]
    d = panning(2)
    d["animation"] = {"start": 1, "end": 8, "tracks": [{"target": "camera.target", "interpolation": mode, "keys": keys}]}
    track = Scene.model_validate(d).animation.tracks[0]
    ts = rng.uniform(0.0, 9.0, 200)
    assert [tuple(float(c) for c in row) for row in track_array(track, ts)] == track_values(track, ts)


def test_a_long_camera_sequence_is_checked_quickly(monkeypatch):
    """2000 frames of a moving camera (catmull_rom keys every frame): the whole-sequence check against camera_keys
    at every frame (measured here: ~0.2 s against ~10 s)."""
    d = panning(2)
    end = 2000
    keys = [{"frame": f, "value": [float(i % 7), 0.0, -4.0 + (i % 3)]} for i, f in enumerate(range(1, end + 1))]
    d["animation"] = {"start": 1, "end": end, "tracks": [{"target": "camera.target", "interpolation": "catmull_rom", "keys": keys}]}
    scene = unchecked(d)
    calls = []
    per_frame = shutter_keys.camera_keys
    monkeypatch.setattr(shutter_keys, "camera_keys", lambda *a, **k: calls.append(a[1]) or per_frame(*a, **k))
    assert shutter_problems(scene) == []
    # quick because no frame takes the per-frame path (counted, not timed: a loaded machine cannot fail it)
    assert calls == [], f"{len(calls)} frames went through camera_keys"
    assert frames_to_check(scene, scene.animation.frames()) == set()


def moving_shapes(rng: np.random.Generator, flatten: str | None, max_coordinate: float = 1e6) -> Scene:
    """Disks and spheres on random scale / rotate / translate tracks (linear and catmull_rom) over 6 frames, the
    shutter [0, 0.5]; ``flatten``: one shape ("disk", "sphere") whose scale passes through 0 at frame 2.5 (the
    close of frame 2's shutter), or "far": one translated beyond ``max_coordinate`` there."""
    d = panning(2)
    d.pop("animation", None)
    shapes, tracks = [], []
    for n in range(8):
        kind = ("disk", "sphere")[n % 2]
        shapes.append({"type": kind, "radius": 0.3, "center": [0.0, 0.0, -3.0]})
        keys = []
        for f in range(1, 7):
            keys.append(
                {
                    "frame": f,
                    "value": {
                        "translate": [float(c) for c in rng.normal(0, 0.5, 3)],
                        "rotate": [float(c) for c in rng.normal(size=4)],
                        "scale": [float(c) for c in rng.uniform(0.5, 2, 3)],
                    },
                }
            )
        if n < 2 and flatten == kind:
            keys[1]["value"]["scale"], keys[2]["value"]["scale"] = [1.0, 1.0, 1.0], [1.0, -1.0, 1.0]
        if n == 0 and flatten == "far":
            keys[1]["value"]["translate"], keys[2]["value"]["translate"] = [0.0, 0.0, 0.0], [0.0, 0.0, 4.0 * max_coordinate]
        interpolation = "linear" if flatten or n % 3 else "catmull_rom"
        tracks.append({"target": f"shapes[{len(d['shapes']) + n}].transform", "interpolation": interpolation, "keys": keys})
    d["shapes"] = d["shapes"] + shapes
    d["camera"]["shutter"] = {"open": 0.0, "close": 0.5}
    scene = unchecked(d)
    return scene.model_copy(update={"animation": Animation.model_validate({"start": 1, "end": 6, "tracks": tracks})})


def outcome(check) -> list[str]:
    """The messages of a contract check: returned, or raised as a SceneError (the ends' own validation)."""
    try:
        return check()
    except SceneError as e:
        return ["raised", *e.messages]


@pytest.mark.parametrize("flatten", [None, "disk", "sphere", "far"])
def test_moving_shapes_ends_decide_as_their_models(flatten, monkeypatch):
    """The shutters' ends: a moving disk or sphere taken without its model where array math shows it valid
    (timeline._trusted_owners): the same decisions and messages as validating every one, and the same scenes."""
    from service.scene import timeline

    limits = Limits(max_coordinate=1000)
    scene = moving_shapes(np.random.default_rng(7), flatten, 1000)
    got = outcome(lambda: timeline.shutter_problems(scene, limits))
    with monkeypatch.context() as m:
        m.setattr(timeline, "_trusted_owners", lambda scene, targets, values, ts, limits: [set() for _ in ts])
        assert got == outcome(lambda: timeline.shutter_problems(scene, limits))
    assert bool(got) == (flatten is not None), got
    if flatten is not None:
        assert "at frame 2.5" in got[1], got
        assert ("max_coordinate" if flatten == "far" else "singular") in got[1], got
        return
    ends = np.array([[f, f + 0.5] for f in range(1, 7)], np.float64).ravel()
    fast = list(timeline.scenes_at_times(scene, ends, limits, arrays=True))
    slow = list(timeline.scenes_at_times(scene, ends, limits))
    for a, b in zip(fast, slow, strict=True):  # the scenes at the ends are the same as validated
        assert a.model_dump() == b.model_dump()
        assert all(np.array_equal(x.matrix(), y.matrix()) for x, y in zip(a.shapes, b.shapes, strict=True))
