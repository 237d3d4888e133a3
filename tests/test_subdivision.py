"""Catmull-Clark: the limit surface of a cube, the rules on a plane, boundaries and creases, counts, the refusal, a render."""

from __future__ import annotations

import httpx
import numpy as np
import pytest
from farm_fixtures import api_farm  # noqa: F401

from service.scene import SceneError, validate_scene
from tests.scenes import scene
from tests.surface_render import render_alpha
from worker.tessellation import subdivision, tessellate_shape

CUBE_V = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
CUBE_Q = np.array([[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]])


def cube_shape(**extra) -> dict:
    return {"type": "mesh", "vertices": CUBE_V.tolist(), "quads": CUBE_Q.tolist(), **extra}


def test_cube_converges_to_its_limit_surface():
    """Vertex i stays vertex i; after one level its limit point has the closed form (n²P + 4Σe + Σf)/(n(n+5))."""
    p1, q1 = subdivision.subdivide(CUBE_V, [CUBE_Q], 1)
    limits = np.stack([subdivision.limit_position(p1, q1, i) for i in range(8)])
    # the corner's limit: on the diagonal, by symmetry, and inside the cube
    np.testing.assert_allclose(np.abs(limits), np.abs(limits[0, 0]), atol=1e-12)
    errors = []
    p, q = p1, q1
    for _ in range(7):
        p, q = subdivision.subdivide(p, [q], 1)
        errors.append(np.abs(p[:8] - limits).max())
    assert errors[-1] < 1e-3
    assert all(b < a for a, b in zip(errors, errors[1:], strict=False))  # it converges, level by level
    # and every vertex of a deep level is near the limit surface: the limit point formula applied there moves it little
    lp = subdivision.limit_position(p, q, 8 + 3)
    assert np.linalg.norm(lp - p[8 + 3]) < 1e-3


def test_rules_reproduce_a_plane_and_keep_boundaries_on_their_curve():
    """On a flat grid every new point stays in the plane; a boundary vertex follows (a + 6P + b)/8."""
    n = 4
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    gx, gy = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0), indexing="ij")
    pts = np.stack([gx, gy, np.zeros_like(gx)], -1).reshape(-1, 3)
    quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    p, q = subdivision.subdivide(pts, [quads], 1)
    assert np.abs(p[:, 2]).max() == 0
    b = idx[0, 2]  # a boundary vertex on x = 0 between (0, 1) and (0, 3)
    np.testing.assert_allclose(p[b], (pts[idx[0, 1]] + 6 * pts[b] + pts[idx[0, 3]]) / 8)
    interior = idx[2, 2]  # regular interior vertex of a uniform grid stays put
    np.testing.assert_allclose(p[interior], pts[interior])


def test_a_crease_stays_sharp():
    """The four edges around the top face (y = 1) creased: a closed crease of two sharp edges per vertex follows the
    B-spline curve rule, so it stays in the plane y = 1, and the face it rings, whose points are averages of points on
    it, stays flat: all (2³ + 1)² of its vertices after 3 levels; uncreased, the cube rounds off."""
    loop = np.array([[2, 3], [3, 7], [7, 6], [6, 2]])
    v, _, _, _ = subdivision.subdivide_mesh(CUBE_V, None, CUBE_Q, 3, creases=loop)
    assert np.isclose(v[:, 1], 1.0).sum() == (2**3 + 1) ** 2
    smooth, _, _, _ = subdivision.subdivide_mesh(CUBE_V, None, CUBE_Q, 3)
    assert smooth[:, 1].max() < 0.99


@pytest.mark.parametrize("levels", [1, 2, 3])
def test_triangle_count_predicted_equals_produced(levels):
    tris = [[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]]  # a tetrahedron of triangles
    tet = {"type": "mesh", "vertices": [[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], "indices": tris, "subdivide": levels}
    s = validate_scene(scene([cube_shape(subdivide=levels), tet]))
    for shape in s.shapes:
        _, f, n, _ = tessellate_shape(shape, s)
        assert len(f) == shape.triangle_count()
    assert s.inline_triangle_count() == 2 * 6 * 4**levels + 2 * 12 * 4 ** (levels - 1)


def test_subdivide_20_is_refused_naming_the_field_before_any_geometry(monkeypatch):
    def boom(*a, **k):  # nothing may be generated to find the count out
        raise AssertionError("geometry generated")

    monkeypatch.setattr(subdivision, "subdivide_once", boom)
    with pytest.raises(SceneError) as e:
        validate_scene(scene([cube_shape(subdivide=20)]))
    assert "shapes[0].subdivide" in str(e.value) and "max_triangles" in str(e.value)


def test_subdivide_20_is_a_422_naming_the_field(api_farm):  # noqa: F811
    with httpx.Client(base_url=api_farm.url, timeout=30) as http:
        r = http.post("/v1/jobs", json=scene([cube_shape(subdivide=20)]))
    assert r.status_code == 422
    assert "shapes[0].subdivide" in r.text


def test_non_manifold_mesh_is_refused():
    tris = [[0, 1, 2], [0, 1, 3], [0, 1, 4]]  # three faces on one edge, two running the same way
    mesh = {"type": "mesh", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], "indices": tris, "subdivide": 1}
    with pytest.raises(SceneError, match=r"shapes\[0\]\.indices: two faces run along an edge"):
        validate_scene(scene([mesh]))


def test_subdivide_with_a_file_is_refused():
    with pytest.raises(SceneError, match=r"shapes\[0\]\.subdivide"):
        validate_scene(scene([{"type": "mesh", "file": "x.obj", "subdivide": 1}]))


def test_render_sees_the_subdivided_cube_inside_the_cube():
    from tests.surface_render import pixel_plane_xy

    alpha = render_alpha(cube_shape(subdivide=2, transform=[{"scale": 0.4}]))
    x, y, px = pixel_plane_xy()
    # the limit surface lies inside the cube (|x|, |y| <= 0.4 seen from z = 3 at its near face z = 0.4) and contains
    # its inscribed sphere's silhouette (radius 0.4 · 0.6 or more, well inside)
    near = 3.0 / (3.0 - 0.4)
    assert np.all(alpha[(np.abs(x) > 0.4 * near + px) | (np.abs(y) > 0.4 * near + px)] < 0.01)
    assert np.all(alpha[np.hypot(x, y) < 0.25] > 0.99)
