"""Animation: frame k of an animated scene is a still render of the scene at time k (service/scene/timeline.py).

The scene is the contract's `animation` block; `scene_at` evaluates it. Renders
are real (PoCL kernels, in process and through the CLI), tiny (24x24, 4 spp).
"""

from __future__ import annotations

import copy
import hashlib
import json

import numpy as np
import pytest
from farm_fixtures import api_farm, exr_channels, render_in_process, tiny_scene  # noqa: F401
from test_cli import clean_env, clfarm

from service.scene import Limits, SceneError, validate_scene
from service.scene.frame_document import frame_document
from service.scene.timeline import frame_seed, scene_at, track_value

FRAME = 3


def animated() -> dict:
    """tiny_scene with its camera, sphere, material, sky and field of view animated over frames 1-5."""
    scene = tiny_scene(width=24, height=24, spp=4, seed=7)
    scene["animation"] = {
        "start": 1,
        "end": 5,
        "fps": 24,
        "tracks": [
            {"target": "camera.eye", "keys": [{"frame": 1, "value": [0, 1, 4]}, {"frame": 5, "value": [1, 1, 4]}]},
            {"target": "camera.fov", "interpolation": "cubic", "keys": [{"frame": f, "value": v} for f, v in ((1, 40), (3, 35), (5, 45))]},
            {
                "target": "shapes[0].transform",
                "keys": [{"frame": 1, "value": {"translate": [0, 0, 0]}}, {"frame": 5, "value": {"translate": [0.5, 0, 0]}}],
            },
            {
                "target": "materials.red.reflectance",
                "interpolation": "step",
                "keys": [{"frame": 1, "value": [0.7, 0.3, 0.2]}, {"frame": 3, "value": [0.2, 0.3, 0.7]}],
            },
            {"target": "lights[0].radiance", "keys": [{"frame": 1, "value": [0.1, 0.1, 0.15]}, {"frame": 5, "value": [0.3, 0.3, 0.35]}]},
        ],
    }
    return scene


def written_at_frame_3() -> dict:
    """The same scene at frame 3, written by hand: each track's value at 3, the frame's seed, no animation."""
    scene = tiny_scene(width=24, height=24, spp=4, seed=frame_seed(7, 3))
    scene["camera"]["eye"] = [0.5, 1, 4]
    scene["camera"]["fov"] = 35
    scene["shapes"][0]["transform"] = [{"translate": [0.25, 0, 0]}]
    scene["materials"]["red"]["reflectance"] = [0.2, 0.3, 0.7]
    scene["lights"][0]["radiance"] = [0.2, 0.2, 0.25]
    return scene


def test_scene_at_sets_every_track_and_reduces_the_block_to_the_frame():
    still = scene_at(validate_scene(animated()), FRAME)
    assert still.camera.eye == (0.5, 1.0, 4.0) and still.camera.fov == 35.0
    assert still.shapes[0].world_center_radius()[0].tolist() == [0.25, 0.6, 0.0]
    assert still.materials["red"].reflectance == (0.2, 0.3, 0.7)
    assert still.lights[0].radiance == (0.2, 0.2, 0.25)
    assert still.integrator.seed == frame_seed(7, FRAME) != 7
    assert (still.animation.start, still.animation.end, still.animation.tracks, still.animation.static_noise) == (3, 3, [], True)
    assert scene_at(still, FRAME) == still, "evaluating a frame's still again changes nothing"
    # The frame's document is a valid scene of its own (what the CLI hands to the still path).
    assert validate_scene(frame_document(animated(), FRAME)) == still


def test_frame_k_rendered_in_process_is_bit_identical_to_the_hand_written_still():
    frame = render_in_process(frame_document(animated(), FRAME))
    still = render_in_process(written_at_frame_3())
    assert float(still.rgba[..., :3].mean()) > 0.01, "a black reference proves nothing"
    assert np.array_equal(frame.rgba, still.rgba) and np.array_equal(frame.depth, still.depth)
    first = render_in_process(frame_document(animated(), 1))
    assert not np.array_equal(first.rgba, still.rgba), "frame 1 differs from frame 3: the tracks moved something"


def test_cli_render_frame_in_process_and_through_a_temporary_farm(tmp_path):
    path = tmp_path / "shot.json"
    path.write_text(json.dumps(animated()))
    still = render_in_process(written_at_frame_3())
    for how in (("--in-process",), ()):
        out = tmp_path / f"frame{len(how)}.exr"
        r = clfarm("render", path, "--frame", FRAME, "-o", out, *how, env=clean_env(), timeout=300)
        assert r.returncode == 0, r.stderr
        ch = exr_channels(out)
        rgba = np.stack([ch["R"], ch["G"], ch["B"], ch["A"]], axis=-1)
        np.testing.assert_allclose(rgba, still.rgba, rtol=1e-5, atol=1e-6)  # the farm: tiles up to float summation order
        if how:
            assert np.array_equal(rgba, still.rgba)
    r = clfarm("render", path, "--frame", 9, "-o", tmp_path / "x.exr", "--in-process")
    assert r.returncode == 2 and "frame: 9 is outside the animation's frames 1-5" in r.stderr, r.stderr


def test_each_frame_has_its_own_seed_unless_static_noise():
    scene = animated()
    scene["animation"]["end"] = 24
    seeds = [scene_at(validate_scene(scene), k).integrator.seed for k in range(1, 25)]
    assert len(set(seeds)) == 24 and 7 not in seeds
    # The documented hash: sha256("clfarm-frame-seed" ‖ seed u32 LE ‖ frame i64 LE), first 4 bytes LE.
    digest = hashlib.sha256(b"clfarm-frame-seed" + (7).to_bytes(4, "little") + (5).to_bytes(8, "little", signed=True)).digest()
    assert seeds[4] == int.from_bytes(digest[:4], "little")
    scene["animation"]["static_noise"] = True
    assert {scene_at(validate_scene(scene), k).integrator.seed for k in range(1, 25)} == {7}


def test_frames_with_nothing_animated_differ_only_by_their_noise_unless_static_noise():
    scene = tiny_scene(width=24, height=24, spp=4, seed=7)
    scene["animation"] = {"start": 1, "end": 2}
    one, two = (render_in_process(frame_document(scene, k)) for k in (1, 2))
    assert not np.array_equal(one.rgba, two.rgba)
    np.testing.assert_allclose(one.rgba.mean(axis=(0, 1)), two.rgba.mean(axis=(0, 1)), rtol=0.25)  # the same picture
    scene["animation"]["static_noise"] = True
    one, two = (render_in_process(frame_document(scene, k)) for k in (1, 2))
    assert np.array_equal(one.rgba, two.rgba)
    assert np.array_equal(one.rgba, render_in_process(tiny_scene(width=24, height=24, spp=4, seed=7)).rgba)


def _with_track(track: dict, **animation) -> dict:
    scene = animated()
    scene["animation"]["tracks"].append(track)
    scene["animation"].update(animation)
    return scene


def _keys(*values, frames=None):
    return [{"frame": f, "value": v} for f, v in zip(frames or range(1, len(values) + 1), values, strict=True)]


@pytest.mark.parametrize(
    "track, message",
    [
        (
            {"target": "shapes[7].transform", "keys": _keys({"translate": [0, 0, 0]})},
            "animation.tracks[5].target: shapes[7] does not exist",
        ),
        ({"target": "lights[3].intensity", "keys": _keys([1, 1, 1])}, "animation.tracks[5].target: lights[3] does not exist"),
        ({"target": "materials.blue.reflectance", "keys": _keys(0.5)}, "animation.tracks[5].target: materials.blue does not exist"),
        ({"target": "camera.focus", "keys": _keys(1.0)}, "tracks[5].target: camera.focus does not exist (a perspective has no field"),
        ({"target": "shapes[0].color", "keys": _keys(1.0)}, "shapes[0].color does not exist (a sphere has no field 'color')"),
        ({"target": "shapes[0].material.ior", "keys": _keys(1.2)}, "is the named material 'red': animate materials.red.FIELD"),
        ({"target": "shapes[1].type", "keys": _keys(1.0)}, "animation.tracks[5].target: shapes[1].type is not animatable"),
        ({"target": "film.width", "keys": _keys(1.0)}, "animation.tracks[5].target: film.width: a target starts with camera."),
        (
            {"target": "camera.eye", "keys": _keys([1, 1, 4])},
            "animation.tracks[5].target: camera.eye is animated by animation.tracks[0] already",
        ),
        (
            {"target": "camera.up", "keys": _keys(1.0)},
            "animation.tracks[5].keys[0].value: camera.up takes a list of 3 numbers, not a number",
        ),
        (
            {"target": "camera.near", "keys": _keys([1, 2])},
            "animation.tracks[5].keys[0].value: camera.near takes a number, not a list of 2",
        ),
        (
            {"target": "shapes[0].center", "keys": _keys({"translate": [0, 1, 0]})},
            "animation.tracks[5].keys[0].value: shapes[0].center takes a list of 3 numbers, not a transform",
        ),
        ({"target": "shapes[1].transform", "keys": _keys([0, 1, 0])}, "shapes[1].transform a transform takes transform keys"),
        (
            {"target": "camera.near", "keys": _keys(0.1, 0.2, frames=[4, 2])},
            "animation.tracks[5].keys[1].frame: 2 is not after keys[0].frame 4",
        ),
        (
            {"target": "camera.up", "keys": [{"frame": 1, "value": [0, 1, 0]}, {"frame": 2, "value": [0, 1]}]},
            "animation.tracks[5].keys[1].value: has 2 components",
        ),
        (
            {"target": "shapes[2].emission", "interpolation": "cubic", "keys": _keys([6] * 3, [0] * 3, [6] * 3, frames=[1, 2, 5])},
            "animation.tracks[5]: at frame 3, shapes[2].emission[0]: must be >= 0",  # the spline undershoots its keys
        ),
        # quaternions that overflow or reach no rotation were refused by a message naming no field
        (
            {"target": "shapes[1].transform", "keys": _keys({"rotate": [1e200, 0, 0, 0]}, {"rotate": [0, 0, 0, 1]})},
            "animation.tracks[5].keys[0].value.rotate.rotate: a rotation quaternion's squared length overflows",
        ),
        (
            {
                "target": "shapes[1].transform",
                "interpolation": "hermite",
                "keys": [
                    {"frame": 1, "value": {"rotate": [0, 0, 0, 1]}, "in_tangent": {}, "out_tangent": {"rotate": [1e308, 0, 0, 0]}},
                    {"frame": 3, "value": {"rotate": [0, 0, 0, 1]}, "in_tangent": {}, "out_tangent": {}},
                ],
            },
            "animation.tracks[5].keys[0].out_tangent.rotate[0]: 1e+308 is beyond 1e+06 per frame",
        ),
        (  # w = 1 + (m0 - m1) / 4 = 0 at frame 2: no rotation there
            {
                "target": "shapes[1].transform",
                "interpolation": "hermite",
                "keys": [
                    {"frame": 1, "value": {"rotate": [0, 0, 0, 1]}, "in_tangent": {}, "out_tangent": {"rotate": [0, 0, 0, -2]}},
                    {"frame": 3, "value": {"rotate": [0, 0, 0, 1]}, "in_tangent": {"rotate": [0, 0, 0, 2]}, "out_tangent": {}},
                ],
            },
            "animation.tracks[5]: a rotation quaternion must be non-zero (at one of the frames 1-5)",
        ),
        (
            {"target": "camera.target", "keys": _keys([0, 1, 4], frames=[5])},
            "animation.tracks[0], animation.tracks[1], animation.tracks[5]: at frame 1, camera.target: must differ from eye",
        ),
    ],
)
def test_a_wrong_track_is_refused_naming_the_track(track, message):
    with pytest.raises(SceneError) as e:
        validate_scene(_with_track(track))
    assert any(message in m for m in e.value.messages), e.value.messages


def test_a_frame_whose_object_fails_its_own_check_names_the_track():
    scene = animated()
    scene["shapes"][0]["emission"] = [1, 1, 1]
    scene["animation"]["tracks"][2]["keys"][1]["value"]["scale"] = [1, 2, 1]  # the sphere's transform: an emitting ellipsoid
    with pytest.raises(SceneError) as e:
        validate_scene(scene)
    assert e.value.messages == [
        "animation.tracks[2]: at frame 2, shapes[0].emission: an ellipsoid (a sphere with a non-uniform scale) cannot emit yet; use a mesh"
    ]


def test_frame_range_limits_shutter_and_frames_outside_the_range():
    with pytest.raises(SceneError, match="animation.end: 0 is before start 1"):
        validate_scene(_with_track({"target": "camera.near", "keys": _keys(0.1)}, end=0))
    with pytest.raises(SceneError, match="animation.end: 11 frames exceed the limit max_frames=10"):
        validate_scene(_with_track({"target": "camera.near", "keys": _keys(0.1)}, end=11), Limits(max_frames=10))
    validate_scene(_with_track({"target": "camera.near", "keys": _keys(0.1)}, end=19, step=2), Limits(max_frames=10))
    with pytest.raises(SceneError, match="animation.tracks: 11 keys exceed the limit max_animation_keys=10"):
        validate_scene(animated(), Limits(max_animation_keys=10))
    scene = validate_scene(animated())
    for bad in (0, 6):
        with pytest.raises(SceneError, match=f"frame: {bad} is outside the animation's frames 1-5"):
            scene_at(scene, bad)
    with pytest.raises(SceneError, match="frame: must be an integer frame number"):
        scene_at(scene, 2.5)
    assert scene_at(scene, np.int64(2)) == scene_at(scene, 2)
    shutter = animated()
    shutter["camera"]["shutter"] = {"open": -0.25, "close": 0.25}
    validate_scene(shutter)  # a camera that moves while the shutter is open is blurred (tests/test_motion_blur.py)
    shutter["camera"]["shutter"] = {"open": 0.0, "close": 0.0}
    validate_scene(shutter)
    # A scene without an animation block is the same at every frame.
    plain = validate_scene(tiny_scene())
    assert scene_at(plain, 40) == plain
    # but `clfarm render --frame K` of a still renders its one frame, 1, and names any other (as submit --frames
    # refuses a still): frame 40 of a scene without animation was rendered as the still
    assert frame_document(tiny_scene(), 1) == scene_at(plain, 1).model_dump(mode="json")
    with pytest.raises(SceneError, match="frame: 40 is not a frame of the scene: it has no animation block, so its one frame is 1"):
        frame_document(tiny_scene(), 40)


def test_transform_tracks_slerp_rotations_and_decompose_matrices():
    from scipy.spatial.transform import Rotation

    from service.scene.animation import Track

    half = np.sin(np.radians(45)), np.cos(np.radians(45))
    trs = Track.model_validate(
        {
            "target": "shapes[0].transform",
            "keys": [
                {"frame": 0, "value": {"scale": 2}},
                {"frame": 2, "value": {"rotate": [0, half[0], 0, half[1]], "translate": [2, 0, 0]}},
            ],
        }
    )
    m = np.asarray(track_value(trs, 1.0)[0]["matrix"])
    r = m[:3, :3] / 1.5  # scale halfway from 2 to 1, rotation halfway from 0° to 90° about y
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(Rotation.from_matrix(r).as_rotvec(), [0, np.radians(45), 0], atol=1e-12)
    np.testing.assert_allclose(m[:3, 3], [1, 0, 0], atol=1e-12)
    rot90 = np.eye(4)
    rot90[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    mat = Track.model_validate(
        {"target": "x", "keys": [{"frame": 0, "value": {"matrix": np.eye(4).tolist()}}, {"frame": 1, "value": {"matrix": rot90.tolist()}}]}
    )
    mid = np.asarray(track_value(mat, 0.5)[0]["matrix"])
    # The entries' average would shrink the object to cos 45°; the polar decomposition keeps it rigid.
    np.testing.assert_allclose(Rotation.from_matrix(mid[:3, :3]).as_euler("xyz", degrees=True), [0, 0, 45], atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(mid[:3, :3]), 1.0, atol=1e-12)
    step = Track.model_validate({**mat.model_dump(), "interpolation": "step"})
    assert np.array_equal(np.asarray(track_value(step, 0.99)[0]["matrix"]), np.eye(4))


def test_an_animated_scene_with_a_bad_track_is_a_422_over_http(api_farm):  # noqa: F811
    import httpx

    scene = _with_track({"target": "shapes[7].transform", "keys": _keys({"translate": [0, 0, 0]})})
    with httpx.Client(base_url=api_farm.url, timeout=30) as http:
        r = http.post("/v1/jobs", json=scene)
        assert r.status_code == 422, r.text
        assert "animation.tracks[5].target: shapes[7] does not exist (the scene has 3 shapes)" in r.json()["errors"]


def test_the_farm_renders_an_animations_one_frame_as_a_still_and_a_sequence_as_frames(api_farm):  # noqa: F811
    """A one-frame animation is a still job (the stored scene is frame 3's still, tracks applied);
    a sequence is a job of frames x tiles (tests/test_farm_frames.py renders them); a photon-mapping
    one also has every frame's photon tasks (tests/test_farm_photon_frames.py renders them)."""
    import httpx

    one = animated()
    one["animation"].update(start=FRAME, end=FRAME)
    with httpx.Client(base_url=api_farm.url, timeout=30) as http:
        r = http.post("/v1/jobs", json=one)
        assert r.status_code == 201, r.text
        stored = http.get(f"/v1/jobs/{r.json()['id']}/scene").json()
        assert stored["camera"]["eye"] == [0.5, 1.0, 4.0] and stored["integrator"]["seed"] == frame_seed(7, FRAME)
        r = http.post("/v1/jobs", json=animated())
        assert r.status_code == 201 and r.json()["tiles"] == 5 * 4, r.text
        job = http.get(f"/v1/jobs/{r.json()['id']}").json()
        assert (job["frames"], job["frame_start"], job["frame_tiles"]) == (5, 1, 4)
        photon = animated()
        photon["integrator"] = {"type": "photon", "spp": 4, "seed": 7}
        r = http.post("/v1/jobs", json=photon)
        assert r.status_code == 201, r.text
        integ = validate_scene(photon).integrator
        assert r.json()["tiles"] == 5 * 4 and r.json()["photon_tasks"] == 5 * integ.passes * integ.photon_tasks, r.json()
        http.post(f"/v1/jobs/{r.json()['id']}/cancel")  # (no worker renders this farm's jobs)


def test_the_flythrough_example_is_valid_and_moves_the_camera():
    from farm_fixtures import REPO

    data = json.loads((REPO / "examples" / "animation" / "flythrough.json").read_text())
    scene = validate_scene(copy.deepcopy(data))
    frames = list(scene.animation.frames())
    assert len(frames) >= 24
    eyes = {scene_at(scene, k).camera.eye for k in frames}
    assert len(eyes) == len(frames)


def test_an_inline_meshs_transform_and_emission_are_animated_and_checked_by_their_types():
    scene = tiny_scene()
    scene["shapes"].append({"type": "mesh", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "indices": [[0, 1, 2]]})
    scene["animation"] = {
        "start": 1,
        "end": 4,
        "tracks": [
            {"target": "shapes[3].transform", "keys": _keys({"translate": [0, 0, 0]}, {"translate": [3, 0, 0]}, frames=[1, 4])},
            {"target": "shapes[3].emission", "keys": _keys([0, 0, 0], [3, 3, 3], frames=[1, 4])},
        ],
    }
    still = scene_at(validate_scene(scene), 2)
    assert np.array_equal(still.shapes[3].matrix()[:3, 3], [1, 0, 0]) and still.shapes[3].emission == (1.0, 1.0, 1.0)
    scene["animation"]["tracks"][0]["keys"][1]["value"]["translate"] = [3e6, 0, 0]
    with pytest.raises(SceneError, match=r"tracks\[0\].keys\[1\].value.translate\[0\]: 3e\+06 is beyond the limit max_coordinate"):
        validate_scene(scene)
    # Every key within the bound, but the spline overshoots it between them: refused at the frame it does.
    scene["animation"]["tracks"][0] = {
        "target": "shapes[3].transform",
        "interpolation": "cubic",
        "keys": _keys({"translate": [0, 0, 0]}, {"translate": [1e6, 0, 0]}, {"translate": [1e6, 0, 0]}, frames=[1, 2, 5]),
    }
    scene["animation"]["end"] = 5
    overshoot = r"animation.tracks\[0\]: at frame 3, shapes\[3\].transform: the steps compose to a matrix entry of 1.41667e\+06"
    with pytest.raises(SceneError, match=overshoot):
        validate_scene(scene)


def test_a_shapes_geometry_track_that_changes_while_the_shutter_is_open_is_refused_by_its_track():
    """Only a shape's transform is motion blurred: a sphere's ``center`` track under an open shutter was
    accepted and rendered at frame k's centre (the same pixels as with the shutter closed), a sharp frame
    where a blurred one was asked for."""

    def scene(track: dict, shutter: bool = True) -> dict:
        d = tiny_scene(width=16, height=16, spp=1)
        d["animation"] = {"start": 1, "end": 5, "tracks": [{"target": "camera.fov", "keys": _keys(40)}, track]}
        if shutter:
            d["camera"]["shutter"] = {"open": -0.25, "close": 0.25}
        return d

    center = {"target": "shapes[0].center", "keys": _keys([0, 0.6, 0], [1, 0.6, 0], frames=[1, 5])}
    with pytest.raises(SceneError) as e:
        validate_scene(scene(center))
    assert e.value.messages == [
        "animation.tracks[1]: shapes[0].center changes while the shutter is open (at frame 1); "
        "only a shape's transform is motion blurred: animate shapes[0].transform instead (e.g. a translate)"
    ]
    # a step radius that jumps at frame 3 (inside frame 3's shutter) is refused there; one that jumps at 3.5,
    # between two frames' shutters, changes during none of them
    radius = {"target": "shapes[0].radius", "interpolation": "step", "keys": _keys(0.6, 0.3, frames=[1, 3])}
    with pytest.raises(SceneError, match=r"tracks\[1\]: shapes\[0\].radius changes while the shutter is open \(at frame 3\)"):
        validate_scene(scene(radius))
    validate_scene(scene({**radius, "keys": _keys(0.6, 0.3, frames=[1, 3.5])}))
    validate_scene(scene(center, shutter=False))  # a closed shutter: frame k's centre is the whole frame
    validate_scene(scene({"target": "shapes[2].emission", "keys": _keys([6] * 3, [1] * 3, frames=[1, 5])}))  # (as a light)
    validate_scene(scene({"target": "shapes[0].center", "keys": _keys([0, 0.6, 0], [0, 0.6, 0])}))  # keys alike: still


def test_an_emitter_that_swings_back_within_the_shutter_is_blurred_over_its_swing():
    """The ceiling light slides out and back within frame 1's shutter [1, 2]: equal at the shutter's ends. Moving
    emitters are blurred (tests/test_motion_emitters.py), so the swing is accepted, and the worker's step choice
    follows it (more than the two ends, where the ends alone would render it sharp at frame k)."""
    from service.scene.timeline import scene_at
    from worker.motion_blur import shutter_steps

    d = tiny_scene(width=16, height=16, spp=1)
    at = {"translate": [0, 2.5, 0], "scale": 0.5}
    out = {"translate": [0.5, 2.5, 0], "scale": 0.5}
    d["animation"] = {"start": 1, "end": 3, "tracks": [{"target": "shapes[2].transform", "keys": _keys(at, out, at, frames=[1, 1.5, 2])}]}
    d["camera"]["shutter"] = {"open": 0.0, "close": 1.0}
    scene = validate_scene(d)
    assert scene.shapes[2].is_emitter()
    steps = shutter_steps(scene_at(scene, 1))
    assert steps is not None and len(steps.times) > 2 and 2 in steps.matrices
    swung = [m[0, 3] for m in steps.matrices[2]]
    assert swung[0] == swung[-1] and max(swung) > swung[0] + 0.1  # out and back within the shutter
    d["camera"]["shutter"] = {"open": 0.0, "close": 0.0}
    assert shutter_steps(scene_at(validate_scene(d), 1)) is None  # an instantaneous shutter: frame k's position


def test_bad_shutter_steps_are_a_422_over_http(api_farm):  # noqa: F811
    """camera.shutter.steps (tests/test_motion_steps.py) outside 2..64 is refused by the API, naming the field."""
    import httpx

    from tests.test_motion_steps import BOX, turning

    d = turning(4, BOX)
    d["camera"]["shutter"]["steps"] = 65
    with httpx.Client(base_url=api_farm.url, timeout=30) as http:
        r = http.post("/v1/jobs", json=d)
    assert r.status_code == 422, r.text
    assert any(e.startswith("camera.shutter.steps") for e in r.json()["errors"]), r.json()


def test_camera_keys_through_a_degenerate_camera_are_a_422_naming_the_shutter_over_http(api_farm):  # noqa: F811
    """A half-turn pan is accepted by the API (its default keys follow the arc); with two keys (the chord through
    the eye) it is a 422 naming camera.shutter and the frame (tests/test_camera_keys_contract.py)."""
    import httpx

    from tests.test_camera_motion_steps import panning

    with httpx.Client(base_url=api_farm.url, timeout=30) as http:
        r = http.post("/v1/jobs", json=panning(1, degrees=180))
        assert r.status_code == 201, r.text
        r = http.post("/v1/jobs", json=panning(1, degrees=180, steps=2))
    assert r.status_code == 422, r.text
    assert any(e.startswith("camera.shutter: at frame 2 the camera's eye passes through its target") for e in r.json()["errors"]), r.json()


def test_moving_spheres_and_disks_over_a_sequence_are_checked_by_array_math_not_by_their_model_at_every_frame(monkeypatch):
    """The contract validated every moving shape's model at every frame: 100 moving spheres over 1000 frames took
    ~50 s of a submit. Spheres and disks whose one track is their transform are now taken by array math over all
    frames (`timeline._trusted_owners`, as for the shutter's ends); one that fails is still refused by its model."""
    from service.scene import timeline

    models = []
    real = timeline._revalidated
    monkeypatch.setattr(timeline, "_revalidated", lambda obj, fields, limits: models.append(obj.type) or real(obj, fields, limits))
    d = tiny_scene(width=8, height=8, spp=1)
    d["shapes"] += [{"type": "sphere", "center": [0.1 * i, 0.2, 0], "radius": 0.05} for i in range(10)]
    d["shapes"].append({"type": "disk", "radius": 0.1, "transform": [{"translate": [0, 1, 0]}]})
    slide = _keys({"translate": [0, 0, 0]}, {"translate": [0.3, 0.1, 0], "rotate": [0, 0.3826834, 0, 0.9238795]}, frames=[1, 40])
    d["animation"] = {"start": 1, "end": 40, "tracks": [{"target": f"shapes[{i}].transform", "keys": slide} for i in range(3, 14)]}
    validate_scene(d)
    assert "sphere" not in models and "disk" not in models, models
    d["animation"]["tracks"][4]["keys"] = _keys({"scale": 1}, {"scale": -1}, frames=[1, 13])  # flat at frame 7
    with pytest.raises(SceneError) as e:
        validate_scene(d)
    assert e.value.messages == [
        "animation.tracks[4]: at frame 7, shapes[7].transform[0].matrix: matrix is singular (its upper 3x3 has zero determinant)"
    ]
