"""The scene contract: what it accepts, and that every refusal names the field.

Bad input must be stopped here, before any kernel: non-finite numbers,
out-of-range indices, empty meshes, zero-size film, unknown materials and
fields, absurd sizes (with limits that an operator configures).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from service.scene import Limits, SceneError, validate_scene
from service.scene.transforms import compose, normal_matrix, rotation
from tests.scenes import cornell_path, scene


def errors_of(d, limits=None):
    with pytest.raises(SceneError) as e:
        validate_scene(d, **({"limits": limits} if limits else {}))
    return e.value.messages


def base():
    return scene([{"type": "sphere"}], lights=[{"type": "point", "position": [0, 2, 0], "intensity": 1}])


def test_examples_validate():
    s = validate_scene(json.loads(cornell_path().read_text()))
    assert len(s.shapes) == 8 and s.film.width == 256
    assert s.inline_triangle_count() == 6 * 2 + 2 * 12


@pytest.mark.parametrize(
    "patch,expected",
    [
        (
            lambda d: d["shapes"].append({"type": "sphere", "material": {"type": "dielectric", "ior": 0.9}}),
            "shapes[1].material.ior: must be > 1",
        ),
        (lambda d: d["film"].update(width=0), "film.width: must be >= 1"),
        (lambda d: d["camera"].update(fov=float("nan")), "camera.fov: must be a finite number"),
        (lambda d: d["camera"].update(eye=[0, float("inf"), 0]), "camera.eye[1]: must be a finite number"),
        (
            lambda d: d["shapes"].append({"type": "mesh", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "indices": [[0, 1, 7]]}),
            "shapes[1].indices[0][2]: 7 is out of range",
        ),
        (
            lambda d: d["shapes"].append({"type": "mesh", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "indices": []}),
            "shapes[1].indices: a mesh needs at least one triangle",
        ),
        (lambda d: d["shapes"].append({"type": "sphere", "material": "chrome"}), "shapes[1].material: unknown material 'chrome'"),
        (lambda d: d["shapes"].append({"type": "torus"}), "shapes[1]: must be one of"),
        (lambda d: d["shapes"][0].update(radius=-1), "shapes[0].radius: must be > 0"),
        (lambda d: d["shapes"][0].update(emission=[1, -2, 0]), "shapes[0].emission[1]: must be >= 0"),
        (lambda d: d["shapes"][0].update(radious=2), "shapes[0].radious: is not a known field"),
        (
            lambda d: d["shapes"][0].update(transform=[{"scale": [1, 2, 1]}], emission=[1, 1, 1]),
            "shapes[0].emission: an ellipsoid (a sphere with a non-uniform scale) cannot emit yet",
        ),
        (lambda d: d["shapes"][0].update(transform=[{"scale": 0}]), "shapes[0].transform[0].scale: scale factors must be non-zero"),
        (lambda d: d["shapes"][0].update(transform=[{"spin": 3}]), "shapes[0].transform[0]: a transform step has exactly one of"),
        (
            lambda d: d["shapes"][0].update(material={"type": "diffuse", "reflectance": 1.5}),
            "shapes[0].material.reflectance[0]: must be <= 1",
        ),
        (lambda d: d["film"].update(filter={"type": "sinc"}), "film.filter: must be one of"),
        (lambda d: d["film"].update(crop={"x0": 0, "y0": 0, "x1": 99, "y1": 4}), "film.crop: must lie inside the film"),
        (lambda d: d["integrator"].update(max_depth=0), "integrator.max_depth: must be >= 1"),
        (
            lambda d: d["lights"].append({"type": "environment", "radiance": 1})
            or d["lights"].append({"type": "environment", "radiance": 2}),
            "lights: at most one environment light",
        ),
        (lambda d: d.pop("camera"), "camera: is required"),
    ],
)
def test_refusals_name_the_field(patch, expected):
    d = base()
    patch(d)
    msgs = errors_of(d)
    assert any(m.startswith(expected) for m in msgs), msgs


def test_limits_are_configurable():
    d = base()
    d["film"].update(width=2000, height=2000)
    d["integrator"]["spp"] = 5000
    msgs = errors_of(d, Limits(max_pixels=1_000_000, max_spp=1024))
    assert any(m.startswith("film: 2000x2000 pixels exceeds the limit max_pixels=1000000") for m in msgs), msgs
    validate_scene(d)  # the defaults allow it
    d = base()
    d["integrator"]["spp"] = 5000
    assert any("spp: 5000 exceeds the limit max_spp=1024" in m for m in errors_of(d, Limits(max_spp=1024)))
    d = base()
    d["shapes"] = [{"type": "sphere"}] * 11
    assert any("11 spheres exceed the limit max_spheres=10" in m for m in errors_of(d, Limits(max_spheres=10)))


def test_invalid_json_is_a_clear_error():
    with pytest.raises(SceneError, match="scene is not valid JSON"):
        validate_scene("{not json")


def test_rotations_are_right_handed_counterclockwise():
    t = math.radians(30)
    c, s = math.cos(t), math.sin(t)
    np.testing.assert_allclose(rotation("x", 30)[:3, :3], [[1, 0, 0], [0, c, -s], [0, s, c]])
    np.testing.assert_allclose(rotation("y", 30)[:3, :3], [[c, 0, s], [0, 1, 0], [-s, 0, c]])
    np.testing.assert_allclose(rotation("z", 30)[:3, :3], [[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_steps_apply_in_order_and_normals_use_inverse_transpose():
    from service.scene.transforms import Scale, Translate

    m = compose([Scale(scale=(2.0, 1.0, 1.0)), Translate(translate=(0.0, 0.0, 5.0))])
    np.testing.assert_allclose(m @ [1, 1, 1, 1], [2, 1, 6, 1])
    # A plane x + y = 0 has normal (1,1,0)/√2; stretched by 2 in x it becomes x/2 + y = 0, normal ∝ (1, 2, 0).
    n = normal_matrix(m) @ np.array([1.0, 1.0, 0.0])
    n /= np.linalg.norm(n)
    np.testing.assert_allclose(n, np.array([1.0, 2.0, 0.0]) / math.sqrt(5))
    tangent = m[:3, :3] @ np.array([1.0, -1.0, 0.0])
    assert abs(tangent @ n) < 1e-12
