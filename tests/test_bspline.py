"""B-spline surfaces: the Cox–de Boor basis, exact normals, the error bound, counts, a render."""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import validate_scene
from service.scene.tessellation_bounds import bspline_surface_segments, open_uniform_knots
from tests.scenes import scene
from tests.surface_render import assert_covers_square, render_alpha
from tests.test_bezier import point_triangle_distance
from worker.tessellation import bezier, bspline, tessellate_shape


def test_open_uniform_basis_is_a_partition_of_unity_and_clamped():
    t = np.linspace(0, 1, 101)
    b = bspline.basis(7, 3, t)
    np.testing.assert_allclose(b.sum(1), 1.0, atol=1e-12)
    assert b.min() >= 0
    assert b[0, 0] == 1.0 and b[-1, -1] == 1.0
    np.testing.assert_array_equal(open_uniform_knots(7, 3), [0, 0, 0, 0, 0.25, 0.5, 0.75, 1, 1, 1, 1])


def test_one_span_bspline_is_the_bezier_patch():
    """With degree + 1 points per direction the open uniform B-spline is the Bézier patch of the same net."""
    net = np.random.default_rng(1).normal(size=(4, 3, 3))
    u, v = np.linspace(0, 1, 7), np.linspace(0, 1, 5)
    s, _, _ = bspline.grid_evaluate(net, 3, 2, u, v)
    ref = bezier.grid_evaluate(net, u, v)[0]
    np.testing.assert_allclose(s, ref, atol=1e-12)


def test_exact_normals_equal_finite_differences():
    g = np.random.default_rng(2).normal(size=(6, 5, 3))
    u, v, h = np.array([0.37]), np.array([0.61]), 1e-6
    _, su, sv = bspline.grid_evaluate(g, 3, 2, u, v)

    def s(a, b):
        return bspline.grid_evaluate(g, 3, 2, np.array([a]), np.array([b]))[0][0, 0]

    np.testing.assert_allclose(su[0, 0], (s(u[0] + h, v[0]) - s(u[0] - h, v[0])) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(sv[0, 0], (s(u[0], v[0] + h) - s(u[0], v[0] - h)) / (2 * h), atol=1e-6)


@pytest.mark.parametrize("degree", [(3, 3), (2, 1), (1, 1)])
def test_tessellation_error_stays_below_tolerance(degree):
    g = np.random.default_rng(3).normal(size=(6, 5, 3))
    tol = 0.02
    nu, nv = bspline_surface_segments(g, *degree, tol, 1024)
    v, f, _, _ = bspline.tessellate_surface(g, *degree, nu, nv)
    rng = np.random.default_rng(4)
    uu, vv = rng.random(200), rng.random(200)
    pts = np.stack([bspline.grid_evaluate(g, *degree, [a], [b])[0][0, 0] for a, b in zip(uu, vv, strict=True)])
    assert point_triangle_distance(pts, v[f]).max() <= tol


def test_triangle_count_predicted_equals_produced():
    g = np.random.default_rng(5).normal(size=(5, 6, 3)).tolist()
    s = validate_scene(scene([{"type": "bspline_surface", "control_points": g, "degree": [2, 3], "tolerance": 0.05}]))
    _, f, _, _ = tessellate_shape(s.shapes[0], s)
    assert len(f) == s.shapes[0].triangle_count(s.view()) == s.inline_triangle_count()


def test_too_few_points_for_the_degree_names_the_field():
    from service.scene import SceneError

    with pytest.raises(SceneError, match=r"shapes\[0\]\.control_points: degree 3 along u needs at least 4"):
        validate_scene(scene([{"type": "bspline_surface", "control_points": [[[0, 0, 0]] * 4] * 3}]))


def test_render_sees_a_flat_surface_where_it_is():
    t = np.linspace(-0.5, 0.5, 5)
    grid = [[[float(x), float(y), 0.0] for y in t] for x in t]
    assert_covers_square(render_alpha({"type": "bspline_surface", "control_points": grid}), 0.5)
