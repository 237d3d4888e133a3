"""glTF animations → clfarm tracks: each sampler type against the glTF specification's interpolation,
computed here (trimesh's quaternion algebra as the independent reference for rotations)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh.transformations as tt
from gltf_builder import quad_builder

from service.importers import FolderSource, ImportRefused, Options, import_bytes
from service.scene import Limits, validate_scene
from service.scene.animation import Track
from service.scene.timeline import scene_at, track_values

FPS = 24.0


def _import(doc: dict, tmp_path, **options):
    return import_bytes("gltf", json.dumps(doc).encode(), "anim.gltf", FolderSource(tmp_path), options=Options(**options))


def _q(xyzw) -> np.ndarray:
    x, y, z, w = xyzw
    return np.array([w, x, y, z])  # trimesh's order


def _spec_value(mode: str, path: str, times, values, t: float, tangents=None) -> np.ndarray:
    """glTF 2.0 §3.11 / appendix C: the sampler's value at second t (held outside the keys)."""
    times, values = np.asarray(times, float), np.asarray(values, float)
    if t <= times[0]:
        return values[0]
    if t >= times[-1]:
        return values[-1]
    k = int(np.searchsorted(times, t, side="right") - 1)
    td = times[k + 1] - times[k]
    u = (t - times[k]) / td
    if mode == "STEP":
        return values[k]
    if mode == "LINEAR":
        if path == "rotation":
            w, x, y, z = tt.quaternion_slerp(_q(values[k]), _q(values[k + 1]), u, shortestpath=True)
            return np.array([x, y, z, w])
        return (1 - u) * values[k] + u * values[k + 1]
    a, b = tangents  # in-tangents, out-tangents (per second)
    p = (2 * u**3 - 3 * u**2 + 1) * values[k] + td * (u**3 - 2 * u**2 + u) * b[k]
    p = p + (-2 * u**3 + 3 * u**2) * values[k + 1] + td * (u**3 - u**2) * a[k + 1]
    return p / np.linalg.norm(p) if path == "rotation" else p


def _trs(t, q, s) -> np.ndarray:
    m = tt.quaternion_matrix(_q(np.asarray(q) / np.linalg.norm(q)))
    m[:3, :3] *= np.asarray(s)
    m[:3, 3] = t
    return m


def _world(track: dict, frame: float) -> np.ndarray:
    (value,) = track_values(Track.model_validate(track), [frame])
    return np.asarray(value[0]["matrix"])


TIMES = [0.0, 0.5, 1.25]
TRANSLATIONS = [[0, 0, 0], [1, 0.5, 0], [1, 2, -1]]
ROTATIONS = [[0, 0, 0, 1], [0, math.sin(0.6), 0, math.cos(0.6)], [math.sin(0.9), 0, 0, math.cos(0.9)]]
PROBES = [0.0, 0.1, 0.5, 0.77, 1.0, 1.25, 2.0]  # seconds: at the keys, between them, past the end


def _animated_doc(mode: str, parent: dict | None = None):
    """A quad on node 0 (child of node 1 when ``parent``), translation and rotation channels of ``mode``."""
    b = quad_builder()
    inp = b.accessor([[t] for t in TIMES], "SCALAR")
    tangents = {}
    if mode == "CUBICSPLINE":
        rng = np.random.default_rng(3)
        tr_a, tr_b = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
        q_a, q_b = 0.3 * rng.normal(size=(3, 4)), 0.3 * rng.normal(size=(3, 4))
        tangents = {"translation": (tr_a, tr_b), "rotation": (q_a, q_b)}
        tr = b.accessor([row for k in range(3) for row in (tr_a[k], TRANSLATIONS[k], tr_b[k])], "VEC3")
        rot = b.accessor([row for k in range(3) for row in (q_a[k], ROTATIONS[k], q_b[k])], "VEC4")
    else:
        tr, rot = b.accessor(TRANSLATIONS, "VEC3"), b.accessor(ROTATIONS, "VEC4")
    mesh = b.node(mesh=0, scale=[1, 1, 3])
    roots = [mesh] if parent is None else [b.node(children=[mesh], **parent)]
    d = b.doc(roots)
    d["animations"] = [
        {
            "channels": [
                {"sampler": 0, "target": {"node": 0, "path": "translation"}},
                {"sampler": 1, "target": {"node": 0, "path": "rotation"}},
            ],
            "samplers": [{"input": inp, "output": tr, "interpolation": mode}, {"input": inp, "output": rot, "interpolation": mode}],
        }
    ]
    return d, tangents


PARENT = {"translation": [0.5, -1, 2], "rotation": [0, 0, math.sin(0.35), math.cos(0.35)], "scale": [2, 2, 2]}


@pytest.mark.parametrize("mode,expect", [("STEP", "step"), ("LINEAR", "linear"), ("CUBICSPLINE", "hermite")])
def test_each_sampler_type_gives_the_specs_values_at_and_between_keys(tmp_path, mode, expect):
    d, tangents = _animated_doc(mode, parent=PARENT)
    r = _import(d, tmp_path)
    scene = validate_scene(r.scene)
    (track,) = r.scene["animation"]["tracks"]
    assert track["target"] == "shapes[0].transform" and track["interpolation"] == expect
    assert not any("resampled" in w for w in r.warnings)  # exact: one level animated under a similarity
    assert (r.scene["animation"]["start"], r.scene["animation"]["end"], r.scene["animation"]["fps"]) == (1, 1 + 30, FPS)
    f32 = lambda a: np.asarray(a, np.float32).astype(np.float64)  # noqa: E731 (the file stores float32)
    p = _trs(PARENT["translation"], PARENT["rotation"], PARENT["scale"])
    for t in PROBES:
        tng = {k: (f32(v[0]), f32(v[1])) for k, v in tangents.items()}
        tr = _spec_value(mode, "translation", TIMES, f32(TRANSLATIONS), t, tng.get("translation"))
        q = _spec_value(mode, "rotation", TIMES, f32(ROTATIONS), t, tng.get("rotation"))
        expected = p @ _trs(tr, q, [1, 1, 3])
        np.testing.assert_allclose(_world(track, 1 + t * FPS), expected, atol=1e-5, err_msg=f"t = {t}")
    # the shape's vertices stay in object space; its rest transform is the node's world matrix
    assert r.scene["shapes"][0]["vertices"][1] == [1.0, 0.0, 0.0]
    still = scene_at(scene, 13)  # frame 13 = second 0.5: the middle key
    tr = _spec_value(mode, "translation", TIMES, f32(TRANSLATIONS), 0.5, tng.get("translation"))
    np.testing.assert_allclose(still.shapes[0].matrix(), p @ _trs(tr, f32(ROTATIONS)[1], [1, 1, 3]), atol=1e-5)


def test_an_animated_parent_is_resampled_at_every_frame_and_exact_there(tmp_path):
    d, _ = _animated_doc("LINEAR")
    child = len(d["nodes"])
    d["nodes"].append({"mesh": 0, "translation": [0, 0, 1]})
    d["nodes"][0]["children"] = [child]
    r = _import(d, tmp_path, fps=10)
    validate_scene(r.scene)
    with pytest.raises(ImportRefused, match=r"animations\[0\]: its tracks \(2, .*\) hold 17 keys.*max_animation_keys=16"):
        import_bytes("gltf", json.dumps(d).encode(), "a.gltf", FolderSource(tmp_path), Limits(max_animation_keys=16), Options(fps=10))
    tracks = {t["target"]: t for t in r.scene["animation"]["tracks"]}
    resampled = tracks["shapes[1].transform"]
    assert [k["frame"] for k in resampled["keys"]] == list(np.arange(1.0, 1 + 12.5 + 1))  # frames 1..14 at 10 fps
    assert any("nodes[1]" in w and "ancestor" in w and "resampled" in w for w in r.warnings)
    f32 = lambda a: np.asarray(a, np.float32).astype(np.float64)  # noqa: E731
    for frame in (1, 4, 7, 14):
        t = (frame - 1) / 10
        tr = _spec_value("LINEAR", "translation", TIMES, f32(TRANSLATIONS), t)
        q = _spec_value("LINEAR", "rotation", TIMES, f32(ROTATIONS), t)
        expected = _trs(tr, q, [1, 1, 3]) @ _trs([0, 0, 1], [0, 0, 0, 1], [1, 1, 1])
        np.testing.assert_allclose(_world(resampled, frame), expected, atol=1e-6)
    assert tracks["shapes[0].transform"]["interpolation"] == "linear" and len(tracks["shapes[0].transform"]["keys"]) == 3


def test_channels_with_different_times_merge_exactly_and_mixed_modes_resample(tmp_path):
    d, _ = _animated_doc("LINEAR")
    b_times = [0.2, 0.9]
    # the rotation channel re-timed: two keys in a data: URI buffer of their own
    import base64

    times = np.asarray(b_times, np.float32).tobytes()
    quats = np.asarray(ROTATIONS[:2], np.float32).tobytes()
    d["buffers"].append(
        {"byteLength": len(times + quats), "uri": "data:application/octet-stream;base64," + base64.b64encode(times + quats).decode()}
    )
    d["bufferViews"] += [
        {"buffer": 1, "byteOffset": 0, "byteLength": len(times)},
        {"buffer": 1, "byteOffset": len(times), "byteLength": len(quats)},
    ]
    nv = len(d["bufferViews"])
    d["accessors"].append({"bufferView": nv - 2, "componentType": 5126, "count": 2, "type": "SCALAR"})
    d["accessors"].append({"bufferView": nv - 1, "componentType": 5126, "count": 2, "type": "VEC4"})
    d["animations"][0]["samplers"][1] = {"input": len(d["accessors"]) - 2, "output": len(d["accessors"]) - 1}
    r = _import(d, tmp_path)
    (track,) = r.scene["animation"]["tracks"]
    frames = [k["frame"] for k in track["keys"]]
    assert frames == pytest.approx([1 + t * FPS for t in sorted({*TIMES, *b_times})], abs=1e-5)
    f32 = lambda a: np.asarray(a, np.float32).astype(np.float64)  # noqa: E731
    for t in (0.1, 0.3, 0.6, 1.0):
        tr = _spec_value("LINEAR", "translation", TIMES, f32(TRANSLATIONS), t)
        q = _spec_value("LINEAR", "rotation", f32(b_times), f32(ROTATIONS[:2]), t)
        np.testing.assert_allclose(_world(track, 1 + t * FPS), _trs(tr, q, [1, 1, 3]), atol=1e-5)
    d["animations"][0]["samplers"][1]["interpolation"] = "STEP"
    mixed = _import(d, tmp_path)
    assert any("mix the interpolations LINEAR, STEP" in w for w in mixed.warnings)


def test_camera_translation_is_exact_and_a_turning_camera_is_resampled(tmp_path):
    d, _ = _animated_doc("LINEAR")
    d["cameras"] = [{"type": "perspective", "perspective": {"yfov": 0.7}}]
    d["nodes"].append({"camera": 0, "translation": [0, 0, 5]})
    cam = len(d["nodes"]) - 1
    d["scenes"][0]["nodes"].append(cam)
    d["animations"][0]["channels"] = [{"sampler": 0, "target": {"node": cam, "path": "translation"}}]
    r = _import(d, tmp_path)
    validate_scene(r.scene)
    tracks = {t["target"]: t for t in r.scene["animation"]["tracks"]}
    assert set(tracks) == {"camera.eye", "camera.target"} and tracks["camera.eye"]["interpolation"] == "linear"
    eye = np.asarray([k["value"] for k in tracks["camera.eye"]["keys"]])
    np.testing.assert_allclose(eye, np.asarray(TRANSLATIONS, np.float32), atol=1e-7)
    np.testing.assert_allclose(np.asarray([k["value"] for k in tracks["camera.target"]["keys"]]) - eye, [[0, 0, -1]] * 3, atol=1e-7)
    d["animations"][0]["channels"].append({"sampler": 1, "target": {"node": cam, "path": "rotation"}})
    turning = _import(d, tmp_path)
    tracks = {t["target"]: t for t in turning.scene["animation"]["tracks"]}
    assert set(tracks) == {"camera.eye", "camera.target", "camera.up"} and len(tracks["camera.up"]["keys"]) == 31
    assert any("the camera" in w and "turns" in w for w in turning.warnings)
    scene = validate_scene(turning.scene)
    t = 10 / FPS  # frame 11
    q = _spec_value("LINEAR", "rotation", TIMES, np.asarray(ROTATIONS, np.float32), t)
    forward = tt.quaternion_matrix(_q(q))[:3, :3] @ [0, 0, -1]
    c = scene_at(scene, 11).camera
    np.testing.assert_allclose(np.subtract(c.target, c.eye), forward, atol=1e-6)


def test_refusals_name_the_sampler(tmp_path):
    d, _ = _animated_doc("CUBICSPLINE")
    d["animations"][0]["samplers"][0]["interpolation"] = "LINEAR"  # 9 outputs for 3 times
    with pytest.raises(ImportRefused, match=r"animations\[0\].samplers\[0\].output: 9 elements, but LINEAR needs 1 per key"):
        _import(d, tmp_path)
    d, _ = _animated_doc("LINEAR")
    d["animations"][0]["samplers"][0]["interpolation"] = "BEZIER"
    with pytest.raises(ImportRefused, match=r"samplers\[0\].interpolation: 'BEZIER'"):
        _import(d, tmp_path)
    d, _ = _animated_doc("LINEAR")
    with pytest.raises(ImportRefused, match="max_animation_keys=4"):
        import_bytes("gltf", json.dumps(d).encode(), "a.gltf", FolderSource(tmp_path), Limits(max_animation_keys=4), Options())
    with pytest.raises(ImportRefused, match="max_frames=10"):
        import_bytes("gltf", json.dumps(d).encode(), "a.gltf", FolderSource(tmp_path), Limits(max_frames=10), Options())
    for key in ("translation", "rotation", "scale"):  # (a matrix beside TRS is refused before the animation is read)
        d["nodes"][0].pop(key, None)
    d["nodes"][0]["matrix"] = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    with pytest.raises(ImportRefused, match=r"nodes\[0\].matrix: an animated node"):
        _import(d, tmp_path)
    d, _ = _animated_doc("LINEAR")
    d["animations"][0]["channels"][0]["target"]["path"] = "colour"
    with pytest.raises(ImportRefused, match=r"channels\[0\].target.path: 'colour'"):
        _import(d, tmp_path)


def test_a_frame_of_an_imported_animation_renders_as_the_hand_written_still(tmp_path):
    """Frame 13 (second 0.5, a LINEAR key) of an animated quad renders bit-identically to the still scene
    written by hand with the quad's transform at that key; ``clfarm render --frame`` takes the .gltf."""
    from farm_fixtures import exr_channels, render_in_process
    from test_cli import clfarm

    from service.scene.timeline import frame_seed

    b = quad_builder()
    inp = b.accessor([[t] for t in TIMES], "SCALAR")
    tr = b.accessor(TRANSLATIONS, "VEC3")
    d = b.doc([b.node(mesh=0)])
    d["materials"] = [{"doubleSided": True, "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.3, 0.1, 1], "metallicFactor": 0}}]
    d["meshes"][0]["primitives"][0]["material"] = 0
    d["cameras"] = [{"type": "perspective", "perspective": {"yfov": 1.2, "znear": 0.01}}]
    d["nodes"].append({"camera": 0, "translation": [1, 1, 3]})
    d["scenes"][0]["nodes"].append(1)
    d["animations"] = [
        {"channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}], "samplers": [{"input": inp, "output": tr}]}
    ]
    (tmp_path / "anim.gltf").write_text(json.dumps(d))
    r = _import(d, tmp_path, spp=2, resolution=(12, 8))
    frame = scene_at(validate_scene(r.scene), 13).model_dump(mode="json")
    by_hand = {
        "name": "anim.gltf",
        "camera": {"eye": [1, 1, 3], "target": [1, 1, 2], "up": [0, 1, 0], "fov": math.degrees(np.float32(1.2)), "near": 0.01, "far": 1e4},
        "film": {"width": 12, "height": 8},
        "integrator": {"type": "path", "spp": 2, "max_depth": 8, "seed": frame_seed(0, 13)},
        "materials": {"material0": {"type": "two_sided", "bsdf": {"type": "gltf_pbr", "base_color": [0.8, 0.3, 0.1], "metallic": 0.0}}},
        "shapes": [
            {
                "type": "mesh",
                "material": "material0",
                "vertices": [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
                "indices": [[0, 1, 2], [0, 2, 3]],
                "normals": [[0, 0, 1]] * 4,
                "uvs": [[0, 0], [1, 0], [1, 1], [0, 1]],
                "transform": [{"translate": [1.0, 0.5, 0.0]}],  # the key at second 0.5
            }
        ],
        "lights": [{"type": "environment", "radiance": [1, 1, 1]}],
    }
    ours, theirs = render_in_process(frame), render_in_process(by_hand)
    assert np.array_equal(ours.rgba, theirs.rgba) and ours.rgba[..., 0].max() > 0
    first = render_in_process(scene_at(validate_scene(r.scene), 1).model_dump(mode="json"))
    assert not np.array_equal(first.rgba, ours.rgba)  # the quad moved
    out = tmp_path / "f13.exr"
    res = clfarm("render", tmp_path / "anim.gltf", "--frame", "13", "--in-process", "-o", out, "--spp", "2", "--resolution", "12x8")
    assert res.returncode == 0, res.stderr
    np.testing.assert_array_equal(exr_channels(out)["R"], ours.rgba[..., 0])


def test_hostile_animation_accessors_are_refused_before_decoding(tmp_path):
    d, _ = _animated_doc("LINEAR")
    times = d["animations"][0]["samplers"][0]["input"]
    d["accessors"][times]["count"] = 1_000  # past its buffer view: refused by the layout check, nothing read
    with pytest.raises(ImportRefused, match=rf"accessors\[{times}\] \(animations\[0\].samplers\[0\].input\).*past the end"):
        _import(d, tmp_path)
    d, _ = _animated_doc("LINEAR")
    d["animations"][0]["channels"][0]["sampler"] = 7
    with pytest.raises(ImportRefused, match=r"channels\[0\].sampler: 7 is not an index of samplers"):
        _import(d, tmp_path)
    d, _ = _animated_doc("LINEAR")
    d["animations"][0]["channels"][1] = {"sampler": 0, "target": {"node": 0, "path": "translation"}}  # two on one property
    with pytest.raises(ImportRefused, match=r"nodes\[0\].translation is animated by two channels"):
        _import(d, tmp_path)
    for bad in (0, -1, "24", 5000):
        with pytest.raises(ImportRefused, match="overrides.fps"):
            Options.from_overrides({"fps": bad})
    assert Options.from_overrides({"fps": 30}).fps == 30.0 and Options.from_overrides({}).fps == 24.0


def test_a_moving_light_gets_an_exact_position_track_and_a_turning_one_a_resampled_direction(tmp_path):
    d, _ = _animated_doc("LINEAR")
    d["extensions"] = {"KHR_lights_punctual": {"lights": [{"type": "spot", "intensity": 683}, {"type": "directional"}]}}
    d["nodes"] += [{"extensions": {"KHR_lights_punctual": {"light": 0}}}, {"extensions": {"KHR_lights_punctual": {"light": 1}}}]
    spot, sun = len(d["nodes"]) - 2, len(d["nodes"]) - 1
    d["scenes"][0]["nodes"] = [spot, sun]  # no mesh: only the lights move
    d["animations"][0]["channels"] = [
        {"sampler": 0, "target": {"node": spot, "path": "translation"}},
        {"sampler": 1, "target": {"node": sun, "path": "rotation"}},
    ]
    r = _import(d, tmp_path)
    scene = validate_scene(r.scene)
    tracks = {t["target"]: t for t in r.scene["animation"]["tracks"]}
    assert set(tracks) == {"lights[0].position", "lights[1].direction"}
    assert tracks["lights[0].position"]["interpolation"] == "linear"
    np.testing.assert_allclose([k["value"] for k in tracks["lights[0].position"]["keys"]], np.asarray(TRANSLATIONS, np.float32))
    assert any("lights[1], directional" in w and "direction resampled" in w for w in r.warnings)
    t = 16 / FPS  # frame 17
    q = _spec_value("LINEAR", "rotation", TIMES, np.asarray(ROTATIONS, np.float32), t)
    np.testing.assert_allclose(scene_at(scene, 17).lights[1].direction, tt.quaternion_matrix(_q(q))[:3, :3] @ [0, 0, -1], atol=1e-6)


def test_key_times_closer_than_the_frame_numbers_are_refused_by_their_sampler_or_resampled(tmp_path):
    """Times 1e-30 s apart are the same frame number (1 + t·fps): they became equal keys, which the scene's check
    refused naming a track of the imported scene (animation.tracks[0].keys[1].frame), not the file's sampler."""

    def doc(translation_times, rotation_times) -> dict:
        b = quad_builder()
        tr_in, rot_in = b.accessor([[t] for t in translation_times], "SCALAR"), b.accessor([[t] for t in rotation_times], "SCALAR")
        tr, rot = b.accessor(TRANSLATIONS, "VEC3"), b.accessor(ROTATIONS, "VEC4")
        b.node(mesh=0)
        d = b.doc([0])
        d["animations"] = [
            {
                "channels": [
                    {"sampler": 0, "target": {"node": 0, "path": "translation"}},
                    {"sampler": 1, "target": {"node": 0, "path": "rotation"}},
                ],
                "samplers": [{"input": tr_in, "output": tr}, {"input": rot_in, "output": rot}],
            }
        ]
        return d

    with pytest.raises(ImportRefused, match=r"samplers\[0\].input: key times 0 s and 1e-30 s are the same frame time at 24 fps"):
        _import(doc([0.0, 1e-30, 1.25], TIMES), tmp_path)
    # each channel's times are apart, their union is not: resampled at every frame (exact there), a valid scene
    res = _import(doc(TIMES, [1e-30, 0.5, 1.25]), tmp_path)
    scene = validate_scene(res.scene)
    (track,) = scene.animation.tracks
    assert [k.frame for k in track.keys] == list(range(1, 32)) and any("resampled" in w for w in res.warnings)
