"""Curves as tubes and ribbons: the centre line's error bound, the tube's radius and outward normals, counts, a render."""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import validate_scene
from service.scene.tessellation_bounds import bezier_curve_segments
from tests.scenes import scene
from tests.surface_render import pixel_plane_xy, render_alpha
from worker.tessellation import bezier, curves, tessellate_shape

POINTS = np.array([[0, 0, 0], [1, 2, 0], [2, -1, 1], [3, 0, 0], [4, 1, -1], [5, 0, 0], [6, 0, 0]], np.float64)


def test_centre_line_error_stays_below_tolerance():
    tol = 0.01
    seg = bezier_curve_segments(POINTS, 3, tol, 1024)
    pos, _ = curves.centre_line(POINTS, "bezier", 3, seg)
    for k in range(2):
        t = np.random.default_rng(k).random(500)
        true = bezier.bernstein(3, t) @ POINTS[3 * k : 3 * k + 4]
        a, b = pos[:-1], pos[1:]  # distance to the polyline
        d = b - a
        s = np.clip(((true[:, None] - a) * d).sum(-1) / (d * d).sum(-1), 0, 1)
        dist = np.linalg.norm(true[:, None] - (a + s[..., None] * d), axis=-1).min(1)
        assert dist.max() <= tol


def test_tube_has_its_radius_and_outward_normals():
    seg = bezier_curve_segments(POINTS, 3, 0.01, 64)
    pos, tan = curves.centre_line(POINTS, "bezier", 3, seg)
    v, f, n, _ = curves.tube(pos, tan, 0.1, 12)
    ring = v.reshape(len(pos), 12, 3)
    np.testing.assert_allclose(np.linalg.norm(ring - pos[:, None], axis=-1), 0.1, rtol=1e-9)
    t = tan / np.linalg.norm(tan, axis=1, keepdims=True)
    assert np.abs((n.reshape(len(pos), 12, 3) * t[:, None]).sum(-1)).max() < 1e-9  # in the plane normal to the tangent
    tri = v[f]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all((fn * n[f].mean(1)).sum(1) > 0)  # wound about the outward normal


@pytest.mark.parametrize(
    "extra",
    [
        {"geometry": "tube", "sides": 6},
        {"geometry": "ribbon", "facing": "camera"},
        {"geometry": "ribbon", "facing": "normal", "normal": [0, 0, 1]},
        {"basis": "bspline", "degree": 2},
    ],
)
def test_triangle_count_predicted_equals_produced(extra):
    shape = {"type": "curve", "control_points": POINTS.tolist(), "width": 0.05, "tolerance": 0.02, **extra}
    s = validate_scene(scene([shape]))
    _, f, _, _ = tessellate_shape(s.shapes[0], s)
    assert len(f) == s.shapes[0].triangle_count(s.view()) == s.inline_triangle_count()


def test_camera_facing_ribbon_faces_the_camera():
    shape = {"type": "curve", "control_points": POINTS.tolist(), "width": 0.05, "geometry": "ribbon"}
    s = validate_scene(scene([shape]))
    v, _, n, _ = tessellate_shape(s.shapes[0], s)
    to_eye = np.asarray(s.camera.eye) - v
    to_eye /= np.linalg.norm(to_eye, axis=1, keepdims=True)
    assert np.all((n * to_eye).sum(1) > 0)


def test_a_bezier_chain_needs_degree_k_plus_one_points():
    from service.scene import SceneError

    with pytest.raises(SceneError, match=r"shapes\[0\]\.control_points: a Bézier chain of degree 3"):
        validate_scene(scene([{"type": "curve", "control_points": POINTS[:5].tolist(), "width": 0.1}]))


def test_render_sees_a_straight_tube_as_a_band():
    line = [[-2.0, 0, 0], [-1.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]]
    alpha = render_alpha({"type": "curve", "control_points": line, "width": 0.4, "sides": 16})
    x, y, px = pixel_plane_xy()
    near = 3.0 / (3.0 - 0.2)  # the tube's silhouette: radius 0.2 at distance ~ 3 - 0.2... bounded by the near side
    assert np.all(alpha[np.abs(y) < 0.2 - px] > 0.99)
    assert np.all(alpha[np.abs(y) > 0.2 * near + px] < 0.01)
