"""The smooth-surface examples: they validate, the compiled triangles are the ones counted, they render; the early count."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from service.scene import validate_scene
from service.scene.json_limits import count_problems
from service.scene.limits import Limits
from tests.scenes import scene

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
NAMES = ["teapot-bezier", "subdivision", "terrain-delaunay", "curves"]


@pytest.mark.parametrize("name", NAMES)
def test_example_compiles_to_the_counted_triangles(name):
    from worker.scene_compile import compile_scene

    s = validate_scene((EXAMPLES / f"{name}.json").read_text())
    compiled = compile_scene(s)
    if name == "terrain-delaunay":  # a terrain is counted at its bound 2n - 5 (exactly 2n - 2 - hull points)
        assert 0.9 * s.inline_triangle_count() < len(compiled.triangles) <= s.inline_triangle_count()
    else:
        assert len(compiled.triangles) == s.inline_triangle_count()
    assert np.all(np.isfinite(compiled.triangles)) and np.all(np.isfinite(compiled.tri_normals))


@pytest.mark.parametrize("name", NAMES)
def test_example_renders_in_process(name):
    from worker.render import render_frame

    d = json.loads((EXAMPLES / f"{name}.json").read_text())
    d["film"].update(width=40, height=30, tile_size=40)
    d["integrator"]["spp"] = 2
    image, _ = render_frame(validate_scene(d))
    rgb = image.rgba[..., :3]
    assert np.all(np.isfinite(rgb)) and rgb.mean() > 0.01
    assert image.rgba[..., 3].mean() > 0.5  # the shapes and the floor fill the frame


def test_teapot_example_is_the_32_patches_of_its_data_file():
    import sys

    sys.path.insert(0, str(EXAMPLES))
    try:
        from make_surfaces import read_bpt
    finally:
        sys.path.pop(0)
    points, patches = read_bpt(EXAMPLES / "surfaces" / "teapot.bpt")
    assert len(points) == 306 and len(patches) == 32
    shape = next(s for s in json.loads((EXAMPLES / "teapot-bezier.json").read_text())["shapes"] if s.get("name") == "teapot")
    assert shape["vertices"] == points and shape["patch_indices"] == patches


def test_the_early_json_count_includes_what_shapes_become():
    cube = {"type": "mesh", "vertices": [[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]}
    cube["quads"] = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    problems = count_problems(scene([dict(cube, subdivide=20)]), Limits())
    assert any(p.startswith("shapes[0].subdivide: 20 levels make") for p in problems)
    net = np.random.default_rng(0).normal(size=(16, 3)).tolist()
    patches = {"type": "bezier_patches", "patches": [net] * 50, "tolerance": 1e-6, "max_segments": 1024}
    problems = count_problems(scene([patches]), Limits(max_triangles=1_000_000))
    assert any(p.startswith("shapes[0].tolerance: makes") for p in problems)
    # within the limits the early pass agrees with the models' count
    d = scene([dict(cube, subdivide=2), dict(patches, tolerance=0.05)])
    assert count_problems(d, Limits(max_triangles=validate_scene(d).inline_triangle_count())) == []
    assert count_problems(d, Limits(max_triangles=validate_scene(d).inline_triangle_count() - 1)) != []


def test_a_shape_type_that_is_not_a_string_is_a_field_error_not_a_crash():
    """Found by the API fuzz test: ``"type": {}`` beside terrain-like fields reached a set lookup (unhashable)."""
    from service.scene import SceneError

    d = scene([{"type": {}, "points": [[0, 0, 0]] * 3}])
    assert count_problems(d, Limits()) == []
    with pytest.raises(SceneError, match=r"shapes\[0\]"):
        validate_scene(d)
