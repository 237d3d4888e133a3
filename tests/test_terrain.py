"""Delaunay terrain: the empty-circumcircle property, the count, the lift to a y-up heightfield, a render."""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import SceneError, validate_scene
from tests.scenes import camera, scene
from tests.surface_render import render_alpha
from worker.tessellation import terrain, tessellate_shape


def circumcircles(xy: np.ndarray, tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b, c = xy[tri[:, 0]], xy[tri[:, 1]], xy[tri[:, 2]]
    d = 2 * (a[:, 0] * (b[:, 1] - c[:, 1]) + b[:, 0] * (c[:, 1] - a[:, 1]) + c[:, 0] * (a[:, 1] - b[:, 1]))
    sa, sb, sc = (a * a).sum(1), (b * b).sum(1), (c * c).sum(1)
    ux = (sa * (b[:, 1] - c[:, 1]) + sb * (c[:, 1] - a[:, 1]) + sc * (a[:, 1] - b[:, 1])) / d
    uy = (sa * (c[:, 0] - b[:, 0]) + sb * (a[:, 0] - c[:, 0]) + sc * (b[:, 0] - a[:, 0])) / d
    centre = np.stack([ux, uy], 1)
    return centre, np.linalg.norm(a - centre, axis=1)


def test_empty_circumcircle_property():
    pts = np.random.default_rng(0).random((300, 3))
    tri = terrain.triangulate(pts)
    centre, r = circumcircles(pts[:, :2], tri)
    d = np.linalg.norm(pts[None, :, :2] - centre[:, None], axis=-1)  # (triangles, points)
    corners = np.zeros_like(d, bool)
    corners[np.arange(len(tri))[:, None], tri] = True
    assert np.all(d[~corners] >= r[:, None].repeat(len(pts), 1)[~corners] * (1 - 1e-9))


def test_count_is_2n_minus_2_minus_hull_and_within_the_contracts_bound():
    from scipy.spatial import ConvexHull

    pts = np.random.default_rng(1).random((200, 3))
    tri = terrain.triangulate(pts)
    h = len(ConvexHull(pts[:, :2]).vertices)
    assert len(tri) == 2 * len(pts) - 2 - h
    s = validate_scene(scene([{"type": "terrain", "points": pts.tolist()}]))
    _, f, _, _ = tessellate_shape(s.shapes[0], s)
    assert len(f) == len(tri) <= s.shapes[0].triangle_count() == 2 * len(pts) - 5


def test_heightfield_is_y_up_with_upward_normals():
    pts = np.random.default_rng(2).random((50, 3))
    v, f, n, uv = terrain.tessellate_terrain(pts)
    np.testing.assert_array_equal(v, pts[:, [0, 2, 1]])
    tri = v[f]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(fn[:, 1] > 0) and np.all(n[:, 1] > 0)
    assert uv.min() == 0 and uv.max() == 1


def test_collinear_points_are_refused():
    with pytest.raises(SceneError, match=r"shapes\[0\]\.points: the \(x, y\) are all on one line"):
        validate_scene(scene([{"type": "terrain", "points": [[0, 0, 1], [1, 1, 2], [2, 2, 0]]}]))


def test_render_sees_the_terrain_from_above():
    g = np.linspace(-0.5, 0.5, 6)
    pts = [[float(x), float(y), 0.05 * float(np.sin(7 * x + 3 * y))] for x in g for y in g]
    top = camera((0, 3, 0), (0, 0, 0), fov=40.0, up=(0, 0, -1))
    alpha = render_alpha({"type": "terrain", "points": pts}, cam=top)
    from tests.surface_render import assert_covers_square

    # seen from +y with up -z, image x is world x and image y is world -z: the square |x|, |z| < 0.5 (heights ~ 0)
    x_alpha = alpha  # same geometry as a square at distance 3, up to the ±0.05 relief (inside the one-pixel margin)
    assert_covers_square(x_alpha, 0.5)
