"""Bézier patches: Bernstein form == de Casteljau, exact normals, the tessellation's error bound, counts, a render."""

from __future__ import annotations

import numpy as np
import pytest

from service.scene import SceneError, validate_scene
from service.scene.tessellation_bounds import bezier_patch_segments
from tests.scenes import scene
from tests.surface_render import assert_covers_square, render_alpha
from worker.tessellation import bezier, tessellate_shape


def random_net(seed: int, n: int = 3, m: int = 3) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n + 1, m + 1, 3))


@pytest.mark.parametrize("degree", [(1, 1), (2, 3), (3, 3), (5, 2)])
def test_de_casteljau_equals_bernstein(degree):
    net = random_net(1, *degree)
    rng = np.random.default_rng(2)
    u, v = rng.random(200), rng.random(200)
    np.testing.assert_allclose(bezier.de_casteljau_surface(net, u, v), bezier.bernstein_surface(net, u, v), atol=1e-12)


def bilinear(corners: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    p00, p01, p10, p11 = corners[0, 0], corners[0, 1], corners[1, 0], corners[1, 1]
    u, v = u[:, None], v[:, None]
    return (1 - u) * (1 - v) * p00 + (1 - u) * v * p01 + u * (1 - v) * p10 + u * v * p11


def test_degree_one_patch_is_its_bilinear_quad():
    corners = np.array([[[0, 0, 0], [0, 1, 0.5]], [[1, 0, -0.3], [1.2, 1.1, 0.9]]], np.float64)
    rng = np.random.default_rng(3)
    u, v = rng.random(100), rng.random(100)
    np.testing.assert_allclose(bezier.bernstein_surface(corners, u, v), bilinear(corners, u, v), atol=1e-12)
    # elevated to bicubic (control points at thirds of the quad) it is still the same surface
    t = np.arange(4) / 3.0
    tu, tv = np.meshgrid(t, t, indexing="ij")
    cubic = bilinear(corners, tu.ravel(), tv.ravel()).reshape(4, 4, 3)
    np.testing.assert_allclose(bezier.bernstein_surface(cubic, u, v), bilinear(corners, u, v), atol=1e-12)


def test_exact_normals_equal_finite_differences():
    net = random_net(4)
    u, v = np.array([0.3, 0.71]), np.array([0.45, 0.2])
    n = bezier.patch_normals(net, u, v)
    h = 1e-6
    for a, uu in enumerate(u):
        for b, vv in enumerate(v):
            su = (bezier.bernstein_surface(net, [uu + h], [vv]) - bezier.bernstein_surface(net, [uu - h], [vv]))[0] / (2 * h)
            sv = (bezier.bernstein_surface(net, [uu], [vv + h]) - bezier.bernstein_surface(net, [uu], [vv - h]))[0] / (2 * h)
            fd = np.cross(su, sv)
            np.testing.assert_allclose(n[a, b], fd / np.linalg.norm(fd), atol=1e-6)


def point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance from each point (k, 3) to the nearest of the triangles (t, 3, 3) (brute force, exact)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    best = np.full(len(p), np.inf)
    for i, q in enumerate(p):
        # project into each triangle's plane, clamp barycentrics by testing edges too
        ab, ac, aq = b - a, c - a, q - a
        d00, d01, d11 = (ab * ab).sum(1), (ab * ac).sum(1), (ac * ac).sum(1)
        d20, d21 = (aq * ab).sum(1), (aq * ac).sum(1)
        den = d00 * d11 - d01 * d01
        v = (d11 * d20 - d01 * d21) / den
        w = (d00 * d21 - d01 * d20) / den
        inside = (v >= 0) & (w >= 0) & (v + w <= 1)
        proj = a + v[:, None] * ab + w[:, None] * ac
        dist = np.where(inside, np.linalg.norm(q - proj, axis=1), np.inf)
        for e0, e1 in ((a, b), (b, c), (c, a)):
            e = e1 - e0
            t = np.clip(((q - e0) * e).sum(1) / np.maximum((e * e).sum(1), 1e-300), 0, 1)
            dist = np.minimum(dist, np.linalg.norm(q - (e0 + t[:, None] * e), axis=1))
        best[i] = dist.min()
    return best


@pytest.mark.parametrize("tol", [0.05, 0.01])
def test_tessellation_error_stays_below_tolerance(tol):
    net = random_net(5)
    seg = bezier_patch_segments(net[None], tol, 1024)
    v, f, _, _ = bezier.tessellate_patches(net[None], seg)
    rng = np.random.default_rng(6)
    u, w = rng.random(300), rng.random(300)
    err = point_triangle_distance(bezier.bernstein_surface(net, u, w), v[f])
    assert err.max() <= tol
    assert err.max() > tol / 100  # a real measurement, not a degenerate one


def teapot_like_shape(**extra) -> dict:
    nets = [random_net(s).reshape(16, 3).tolist() for s in (7, 8, 9)]
    return {"type": "bezier_patches", "patches": nets, "tolerance": 0.02, **extra}


def test_triangle_count_predicted_equals_produced():
    d = scene([teapot_like_shape(), teapot_like_shape(pixel_tolerance=0.5)])
    s = validate_scene(d)
    for shape in s.shapes:
        _, f, _, _ = tessellate_shape(shape, s)
        assert len(f) == shape.triangle_count(s.view())
    assert s.inline_triangle_count() == sum(len(tessellate_shape(sh, s)[1]) for sh in s.shapes)
    # the pixel tolerance only refines
    assert s.shapes[1].triangle_count(s.view()) >= s.shapes[0].triangle_count(s.view())


def test_teapot_format_equals_inline_patches():
    nets = np.stack([random_net(s) for s in (10, 11)])
    verts = nets.reshape(-1, 3)
    d = scene([{"type": "bezier_patches", "vertices": verts.tolist(), "patch_indices": np.arange(32).reshape(2, 16).tolist()}])
    s = validate_scene(d)
    np.testing.assert_array_equal(s.shapes[0].nets(), nets)


def test_too_many_triangles_is_refused_naming_the_field():
    shape = teapot_like_shape(tolerance=1e-6, max_segments=1024)
    with pytest.raises(SceneError) as e:
        validate_scene(scene([shape] * 8), _limits(max_triangles=1_000_000))
    assert "shapes[0].tolerance" in str(e.value) and "max_triangles" in str(e.value)


def test_bad_patch_index_names_the_field():
    with pytest.raises(SceneError, match=r"shapes\[0\]\.patch_indices\[0\]\[3\]"):
        validate_scene(scene([{"type": "bezier_patches", "vertices": [[0, 0, 0]] * 16, "patch_indices": [[0, 0, 0, 99] + [0] * 12]}]))


def _limits(**kw):
    from service.scene.limits import Limits

    return Limits(**kw)


def test_render_sees_a_flat_patch_where_it_is():
    t = np.arange(4) / 3.0 - 0.5  # the square [-0.5, 0.5]² at z = 0 as a bicubic patch
    pts = [[float(x), float(y), 0.0] for x in t for y in t]
    assert_covers_square(render_alpha({"type": "bezier_patches", "patches": [pts]}), 0.5)


def test_pixel_tolerance_is_finer_near_the_camera_and_bounds_the_projected_error():
    """At distance d a pixel spans 2·d·tan(fov/2)/height: a patch nearer the camera gets more triangles."""
    from service.scene.tessellation_bounds import pixel_tolerance

    net = random_net(12) * 0.2
    shape = {"type": "bezier_patches", "patches": [net.reshape(16, 3).tolist()], "tolerance": 1.0, "pixel_tolerance": 1.0}
    counts = []
    for z in (-20.0, -5.0, 1.0):
        s = validate_scene(scene([dict(shape, transform=[{"translate": [0, 0, z]}])]))
        counts.append(s.shapes[0].triangle_count(s.view()))
    assert counts[0] < counts[1] < counts[2]
    # the conversion itself: 1 pixel of a 16-pixel-high film at 40° and distance 3 from the eye
    tol = pixel_tolerance(1.0, np.array([[0.0, 0.0, 0.0]]), (0.0, 0.0, 3.0), 2 * np.tan(np.radians(20)) / 16)
    np.testing.assert_allclose(tol, 2 * 3 * np.tan(np.radians(20)) / 16)


def test_an_orthographic_camera_has_the_same_pixel_tolerance_at_every_distance():
    """An orthographic pixel spans film height / height world units wherever the patch is (it has no fov),
    and the early count on the parsed JSON agrees with the model's."""
    from service.scene.json_limits import count_problems
    from service.scene.limits import DEFAULT_LIMITS

    net = random_net(12) * 0.2
    shape = {"type": "bezier_patches", "patches": [net.reshape(16, 3).tolist()], "tolerance": 1.0, "pixel_tolerance": 0.5}
    counts = []
    for z in (-20.0, -5.0, 1.0):
        doc = scene([dict(shape, transform=[{"translate": [0, 0, z]}])])
        doc["camera"] = {**{k: v for k, v in doc["camera"].items() if k != "fov"}, "type": "orthographic", "film_height": 2.0}
        s = validate_scene(doc)
        assert s.view().per_distance == 0.0 and s.view().constant == 2.0 / s.film.height
        counts.append(s.shapes[0].triangle_count(s.view()))
        assert count_problems(doc, DEFAULT_LIMITS) == []
    assert counts[0] == counts[1] == counts[2] > 2
