"""The scene contract refuses cheaply and strictly: limits are counted on the parsed JSON before any
model is built, nesting depth is bounded (a 422, not a 500), numbers are strict (no "16" for 16, no
true for 1) and coordinates are bounded by ``max_coordinate``. In process, and through the API."""

from __future__ import annotations

import copy
import json

import httpx
import pytest
from farm_fixtures import api_farm, tiny_scene  # noqa: F401

from service.scene import Limits, Scene, SceneError, validate_scene


@pytest.fixture(scope="module")
def http(api_farm):
    with httpx.Client(base_url=api_farm.url, timeout=60) as c:
        yield c


def messages(data, limits: Limits | None = None) -> list[str]:
    with pytest.raises(SceneError) as e:
        validate_scene(data, **({"limits": limits} if limits else {}))
    return e.value.messages


def submit_errors(http, body: bytes) -> list[str]:
    r = http.post("/v1/jobs", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    return r.json()["errors"]


def many_spheres(n: int) -> dict:
    d = tiny_scene()
    d["shapes"] = [{"type": "sphere", "center": [0, 0, 0], "radius": 0.1}] * n
    return d


@pytest.fixture
def models_built(monkeypatch):
    """Counts every way a Scene model can be built from a document."""
    count = [0]
    for name in ("model_validate", "model_validate_json"):
        original = getattr(Scene, name)

        def counting(*a, _original=original, **kw):
            count[0] += 1
            return _original(*a, **kw)

        monkeypatch.setattr(Scene, name, counting)
    return count


@pytest.mark.parametrize("as_text", [False, True])
def test_too_many_spheres_are_refused_before_any_model_is_built(models_built, as_text):
    d = many_spheres(100_001)
    errors = messages(json.dumps(d) if as_text else d)
    assert "shapes: 100001 shapes exceed the limit max_shapes=100000" in errors
    assert models_built[0] == 0


@pytest.mark.parametrize(
    "limits, needle",
    [
        (Limits(max_triangles=10), "shapes: 12 triangles exceed the limit max_triangles=10"),
        (Limits(max_lights=0), "lights: 1 lights exceed the limit max_lights=0"),
        (Limits(max_inline_vertices=3), "shapes[4].vertices: 8 exceeds the limit max_inline_vertices=3"),
        (Limits(max_volume_voxels=100), "volume.dims: 8x8x8 = 512 voxels exceed the limit max_volume_voxels=100"),
        # a million keys (25 MB of JSON) took 20 s and 1.5 GiB to build before the model's own count refused them
        (Limits(max_animation_keys=1), "animation.tracks: 2 keys exceed the limit max_animation_keys=1"),
    ],
)
def test_every_count_is_taken_on_the_json(models_built, limits, needle):
    d = tiny_scene()
    d["shapes"].append({"type": "box"})  # 12 triangles; two rectangles add 4 more
    d["shapes"].append({"type": "mesh", "vertices": [[0, 0, 0]] * 8, "indices": [[0, 1, 2]]})
    d["integrator"] = {"type": "volume", "spp": 1}
    transfer = {"points": [[0, 0, 0, 0, 0], [1, 1, 1, 1, 1]]}
    d["volume"] = {"file": "g.raw", "dims": [8, 8, 8], "dtype": "uint8", "step": 0.05, "transfer": transfer}
    d["animation"] = {
        "start": 1,
        "end": 2,
        "tracks": [{"target": "camera.fov", "keys": [{"frame": 1, "value": 40}, {"frame": 2, "value": 41}]}],
    }
    errors = messages(d, limits)
    if "triangles" in needle:
        needle = needle.replace("12 triangles", "17 triangles")  # box 12 + 2 rectangles + 1 inline triangle
    assert needle in errors, errors
    assert models_built[0] == 0


def nested(depth: int) -> str:
    return '{"name": ' + "[" * depth + "]" * depth + "}"


@pytest.mark.parametrize("depth", [100, 1000, 100_000])
def test_a_deeply_nested_scene_is_refused(depth):
    assert messages(nested(depth)) == ["scene: nested deeper than 64 levels of arrays and objects (the limit max_json_depth)"]


def test_a_deeply_nested_scene_is_a_422_not_a_500(http):
    errors = submit_errors(http, nested(1000).encode())
    assert errors == ["scene: nested deeper than 64 levels of arrays and objects (the limit max_json_depth)"]


@pytest.mark.parametrize(
    "path, value, needle",
    [
        (("film", "width"), "16", "film.width: input should be a valid integer"),
        (("film", "width"), True, "film.width: input should be a valid integer"),
        (("integrator", "spp"), 4.0, "integrator.spp: input should be a valid integer"),
        (("camera", "fov"), "40", "camera.fov: input should be a valid number"),
        (("camera", "fov"), True, "camera.fov: input should be a valid number"),
    ],
)
def test_numbers_are_strict(http, path, value, needle):
    d = tiny_scene()
    d[path[0]][path[1]] = value
    assert needle in messages(d)
    assert needle in messages(json.dumps(d))
    assert needle in submit_errors(http, json.dumps(d).encode())


def test_an_int_where_a_float_is_expected_is_fine():
    d = tiny_scene()
    d["camera"]["fov"] = 40
    assert validate_scene(d).camera.fov == 40.0


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda d: d["shapes"][0].update(center=[1e308, 0, 0]), "shapes[0].center[0]: 1e+308 is beyond the limit max_coordinate=1000000"),
        (lambda d: d["shapes"][0].update(radius=1e300), "shapes[0].radius: 1e+300 is beyond the limit max_coordinate=1000000"),
        (lambda d: d["camera"].update(eye=[0, -2e6, 4]), "camera.eye[1]: -2e+06 is beyond the limit max_coordinate=1000000"),
        (
            lambda d: d["shapes"][1]["transform"].append({"translate": [0, 0, 1e9]}),
            "shapes[1].transform[2].translate[2]: 1e+09 is beyond the limit max_coordinate=1000000",
        ),
        (
            lambda d: d["shapes"][0].update(transform=[{"scale": 1000}] * 3),
            "shapes[0].transform: the steps compose to a matrix entry of 1e+09, beyond the limit max_coordinate=1000000",
        ),
    ],
)
def test_coordinates_are_bounded(http, edit, needle):
    d = copy.deepcopy(tiny_scene())
    edit(d)
    assert any(needle in m for m in messages(d)), messages(d)
    assert any(needle in m for m in submit_errors(http, json.dumps(d).encode()))


def test_the_examples_still_validate():
    from pathlib import Path

    for path in sorted((Path(__file__).parent.parent / "examples").glob("*.json")):
        validate_scene(path.read_text())
