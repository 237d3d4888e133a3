"""The shutter's step choice, made cheap (worker/motion_blur.py: shutter_steps, auto_steps; service/scene/timeline.py:
tracks_matrices, scenes_at_times, shutter_problems), against the way it was made before: the whole scene evaluated
and validated at every probe time (scene_at_time), each moving shape's box by a mask over the frame's triangles.

* On varied scenes (translations, turns, a swing back to where it started, step and Catmull-Rom tracks, keys given
  as matrices, tracks with different key times, a moving camera, many shapes) the new K, moving shapes and step
  matrices are the brute force's: K exactly, the ends bit for bit, the steps in between to rounding.
* The contract (`shutter_problems`) gives the same answers as evaluating the scene at each shutter's ends: a moving
  emitter at a later frame is refused naming it, a value refused at a shutter's end raises the same SceneError.
"""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import SceneError, validate_scene
from service.scene.shutter_keys import AUTO_MAX_STEPS, CHORD_TOLERANCE, PROBE_INTERVALS, shutter_times
from service.scene.timeline import scene_at, scene_at_time, shutter_problems, track_values, tracks_values
from worker.motion_blur import shutter_steps

FRAME = 2


def _quat(axis: int, degrees: float) -> list[float]:
    q = [0.0, 0.0, 0.0, float(np.cos(np.radians(degrees) / 2))]
    q[axis] = float(np.sin(np.radians(degrees) / 2))
    return q


def varied(seed: int, n: int = 24, camera: bool = False, shutter=(-0.5, 0.5)) -> dict:
    """``n`` shapes (spheres, disks, rectangles, a small mesh) with random motions of several kinds."""
    rng = np.random.default_rng(seed)
    shapes: list[dict] = []
    tracks: list[dict] = []
    for j in range(n):
        kind = ["sphere", "disk", "rectangle", "mesh"][j % 4]
        shape: dict = {"type": kind}
        if kind == "mesh":
            shape.update(vertices=rng.normal(size=(4, 3)).tolist(), indices=[[0, 1, 2], [0, 2, 3]])
        elif kind != "rectangle":
            shape["radius"] = float(rng.uniform(0.1, 0.4))
        shapes.append(shape)
        motion = j % 6
        t = rng.normal(size=3)
        if motion == 0:  # a translation (keys at 1 and 3: shared by many tracks)
            keys = [{"frame": 1, "value": {"translate": (-t).tolist()}}, {"frame": 3, "value": {"translate": t.tolist()}}]
            tracks.append({"target": f"shapes[{j}].transform", "keys": keys})
        elif motion == 1:  # a turn and a slide, its own key times
            a = float(rng.uniform(10, 170))
            keys = [
                {"frame": 1.0, "value": {"translate": t.tolist(), "rotate": _quat(j % 3, -a)}},
                {"frame": 2.7, "value": {"translate": (t * 0.5).tolist(), "rotate": _quat(j % 3, a), "scale": [1, 2, 1]}},
            ]
            tracks.append({"target": f"shapes[{j}].transform", "keys": keys})
        elif motion == 2:  # a swing out and back within the shutter: the same at its open and close
            keys = [
                {"frame": f, "value": {"rotate": _quat(1, d), "translate": t.tolist()}} for f, d in ((1.5, 0.0), (2.0, 40.0), (2.5, 0.0))
            ]
            tracks.append({"target": f"shapes[{j}].transform", "keys": keys})
        elif motion == 3:  # a Catmull-Rom turn through several keys
            keys = [{"frame": float(f), "value": {"rotate": _quat(2, 30.0 * f), "translate": [float(f), 0.0, 0.0]}} for f in range(1, 5)]
            tracks.append({"target": f"shapes[{j}].transform", "interpolation": "catmull_rom", "keys": keys})
        elif motion == 4:  # keys given as matrices, stepped halfway through the shutter
            m0, m1 = np.eye(4), np.eye(4)
            m1[:3, :3] = np.diag([1.0, 0.5, 2.0])
            m1[:3, 3] = t
            keys = [{"frame": 1, "value": {"matrix": m0.tolist()}}, {"frame": 2.2, "value": {"matrix": m1.tolist()}}]
            tracks.append({"target": f"shapes[{j}].transform", "interpolation": "step", "keys": keys})
        # motion 5: holds still
    if camera:
        tracks.append({"target": "camera.eye", "keys": [{"frame": 1, "value": [-1, 0, 8]}, {"frame": 3, "value": [1, 0.5, 7]}]})
    return {
        "camera": {"eye": [0, 0, 8], "target": [0, 0, 0], "fov": 50, "shutter": {"open": shutter[0], "close": shutter[1]}},
        "film": {"width": 16, "height": 16, "tile_size": 16},
        "integrator": {"type": "path", "spp": 1, "max_depth": 2, "seed": 1},
        "shapes": shapes,
        "lights": [{"type": "environment", "radiance": 0.5}],
        "animation": {"start": 1, "end": 3, "tracks": tracks},
    }


def brute_force(still, triangles=None, owner=None) -> tuple[int, list[int], dict[int, np.ndarray]]:
    """(K, the moving shapes, their matrices at the K steps) as before: the whole scene at every probe time."""
    u = np.linspace(0.0, 1.0, PROBE_INTERVALS + 1)
    probes = np.array([[s.matrix() for s in scene_at_time(still, float(t)).shapes] for t in shutter_times(still, u)])
    moving = [i for i in range(len(still.shapes)) if not np.all(probes[:, i] == probes[0, i])]
    need = 1
    for i in moving:
        shape = still.shapes[i]
        if shape.type == "sphere":
            c, r = np.asarray(shape.center), shape.radius
            corners = np.array([[(c - r, c + r)[b >> a & 1][a] for a in range(3)] for b in range(8)])
            world = corners @ shape.matrix()[:3, :3].T + shape.matrix()[:3, 3]
            size = float(np.linalg.norm(world.max(0) - world.min(0)))
        else:
            if triangles is None:
                cube = np.array([[(-1.0, 1.0)[b >> a & 1] for a in range(3)] for b in range(8)])
                world = cube @ shape.matrix()[:3, :3].T + shape.matrix()[:3, 3]
                lo, hi = world.min(0), world.max(0)
            else:
                mine = triangles[owner == i].reshape(-1, 3)
                if not len(mine):
                    continue
                lo, hi = mine.min(0).astype(np.float64), mine.max(0).astype(np.float64)
            box = np.array([[(lo, hi)[b >> a & 1][a] for a in range(3)] for b in range(8)])
            inv = np.linalg.inv(shape.matrix())
            corners, size = box @ inv[:3, :3].T + inv[:3, 3], float(np.linalg.norm(hi - lo))
        path = np.einsum("kij,cj->kci", probes[:, i, :3, :3], corners) + probes[:, i, None, :3, 3]
        bend = np.linalg.norm(path[2:] - 2 * path[1:-1] + path[:-2], axis=2).max() * PROBE_INTERVALS**2
        if size > 0 and bend > 0:
            need = max(need, int(np.ceil(np.sqrt(bend / (8 * CHORD_TOLERANCE * size)) - 1e-9)))
    k = int(min(max(need + 1, 2), AUTO_MAX_STEPS))
    steps = [scene_at_time(still, float(t)).shapes for t in shutter_times(still, np.linspace(0.0, 1.0, k))]
    return k, moving, {i: np.array([s[i].matrix() for s in steps]) for i in moving}


@pytest.mark.parametrize("seed,camera,with_triangles", [(1, False, False), (2, True, False), (3, False, True), (4, True, True)])
def test_the_step_choice_is_the_brute_forces(seed, camera, with_triangles):
    still = scene_at(validate_scene(varied(seed, camera=camera)), FRAME)
    triangles = owner = None
    if with_triangles:  # a frame's triangles: a few random ones per shape (shape 7 has none)
        rng = np.random.default_rng(seed)
        owner = np.repeat(np.array([i for i in range(len(still.shapes)) if i != 7]), 3)
        triangles = rng.normal(size=(len(owner), 3, 3)).astype(np.float32)
    k, moving, matrices = brute_force(still, triangles, owner)
    steps = shutter_steps(still, triangles, owner)
    assert steps is not None
    assert len(steps) == k and sorted(steps.matrices) == sorted(moving)
    assert k > 2 and len(moving) >= 16  # the scene is not trivial: turns, swings (shape 2, 8, ...) move
    assert 2 in moving  # a swing back to where it started
    for i in moving:
        np.testing.assert_array_equal(steps.matrices[i][[0, -1]], matrices[i][[0, -1]])
        np.testing.assert_allclose(steps.matrices[i], matrices[i], rtol=0, atol=1e-12)


def test_many_shapes_and_translations_only():
    """40 shapes: the brute force's K; their translations alone (the tracks sharing key times: one array operation)
    move linearly, K = 2."""
    doc = varied(5, n=40)
    still = scene_at(validate_scene(doc), FRAME)
    assert len(shutter_steps(still)) == brute_force(still)[0] > 2
    doc["animation"]["tracks"] = [t for t in doc["animation"]["tracks"] if all(set(k["value"]) == {"translate"} for k in t["keys"])]
    assert len(doc["animation"]["tracks"]) >= 5
    still = scene_at(validate_scene(doc), FRAME)
    steps = shutter_steps(still)
    assert steps is not None and len(steps) == brute_force(still)[0] == 2 and len(steps.matrices) == len(doc["animation"]["tracks"])


def opened(doc: dict, shutter=(-0.5, 0.5)):
    """The scene validated with its shutter closed, then opened (past the contract: what it would be given)."""
    scene = validate_scene({**doc, "camera": {**doc["camera"], "shutter": {"open": 0.0, "close": 0.0}}})
    return scene.model_copy(
        update={"camera": scene.camera.model_copy(update={"shutter": type(scene.camera.shutter)(open=shutter[0], close=shutter[1])})}
    )


def test_the_contract_matches_the_scene_at_each_shutter_end():
    doc = varied(6, n=12, camera=True)
    doc["animation"]["end"] = 6
    assert shutter_problems(validate_scene(doc)) == []
    # an emitting disk that starts to move (and flatten) at frame 4 is blurred (tests/test_motion_emitters.py)
    doc["shapes"][5]["emission"] = [1, 1, 1]
    keys = [
        {"frame": 1, "value": {"translate": [0, 0, 0]}},
        {"frame": 3.6, "value": {"translate": [0, 0, 0]}},
        {"frame": 5, "value": {"translate": [1, 0, 0], "scale": [1, 0.5, 1]}},
    ]
    doc["animation"]["tracks"].append({"target": "shapes[5].transform", "keys": keys})
    assert shutter_problems(validate_scene(doc)) == []
    # an emitting sphere that does so is an emitting ellipsoid from frame 4 on: refused there by the sphere's model
    doc["shapes"][5] = {"type": "sphere", "radius": 0.3, "emission": [1, 1, 1]}
    with pytest.raises(SceneError) as e:
        validate_scene(doc)
    assert "animation.tracks[11]: at frame 4, shapes[5].emission: an ellipsoid" in str(e.value)


def test_a_value_refused_at_a_shutter_end_is_the_same_error():
    """A disk's scale through zero at time 2.5 only (frames 1, 2, 3 are valid): refused at frame 2's shutter close,
    with the same SceneError as the scene evaluated there."""
    doc = varied(7, n=4)
    keys = [{"frame": 1, "value": {"scale": [1, 1, 1]}}, {"frame": 3, "value": {"scale": [1, -1 / 3, 1]}}]
    doc["animation"]["tracks"] = [{"target": "shapes[1].transform", "keys": keys}]
    scene = opened(doc)
    with pytest.raises(SceneError) as new:
        shutter_problems(scene)
    with pytest.raises(SceneError) as old:
        scene_at_time(scene, 2.5)
    assert str(new.value) == str(old.value) and "at frame 2.5, shapes[1].transform" in str(new.value)


def test_the_ends_tracks_are_evaluated_bit_for_bit():
    """`tracks_values` (the linear transform tracks sharing key times together) is `track_values`, bit for bit, at
    times between, at and beyond the keys; so the shutter's ends are the scenes `scene_at_time` gives."""
    scene = opened(varied(8, n=30, camera=True))
    ts = np.array([0.5, 1.0, 1.25, 1.75, 2.0, 2.3, 2.75, 3.0, 3.5])
    assert tracks_values(scene.animation.tracks, ts) == [track_values(t, ts) for t in scene.animation.tracks]
    still = scene_at(scene, FRAME)
    steps = shutter_steps(still)
    for end, t in zip(steps.ends, shutter_times(still, [0.0, 1.0]), strict=True):
        assert end == scene_at_time(still, float(t))
