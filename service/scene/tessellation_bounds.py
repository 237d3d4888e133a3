"""How finely a smooth shape is cut into triangles: segment counts from a tolerance, in closed form.

The contract counts the triangles a Bézier patch, a B-spline surface or a
curve will become before anything is generated (the scene limit
``max_triangles``), and the worker's tessellators (`worker.tessellation`) cut
with exactly these counts, so the count predicted is the count produced.

The bound. A surface S(u, v) is replaced over each grid cell of steps
(hu, hv) by two triangles that interpolate it at the corners. For a point of a
triangle with barycentric weights λᵢ at corners xᵢ, Taylor's theorem gives
‖S − L S‖ ≤ ½ Σ λᵢ (Muu duᵢ² + 2 Muv |duᵢ dvᵢ| + Mvv dvᵢ²), where M are bounds of
the second partials' norms; Σ λᵢ duᵢ² is a variance of a variable in an
interval of width hu, so at most hu²/4, and Cauchy–Schwarz bounds the cross
term, hence

    chordal deviation ≤ (Muu hu² + 2 Muv hu hv + Mvv hv²) / 8
                      ≤ ((Muu + Muv) hu² + (Mvv + Muv) hv²) / 8.

So Nu = ⌈√((Muu + Muv) / (4 tol))⌉ and Nv = ⌈√((Mvv + Muv) / (4 tol))⌉
segments keep the deviation under ``tol`` (a curve: N = ⌈√(M / (8 tol))⌉).
The M come from the control net, with no sampling: a Bézier's second
derivative is n(n−1) times a Bernstein blend of the net's second differences,
so ‖S_uu‖ ≤ n(n−1)·max‖Δ²ᵤP‖ (and ‖S_uv‖ ≤ n·m·max‖ΔᵤΔᵥP‖); a B-spline's is a
blend (a partition of unity) of its derivative control points
p(p−1)·(divided second differences over the knots). Each count is then clamped
to [1, ``max_segments``]; a B-spline's is rounded up to a multiple of its knot
spans, so that grid lines lie on the knots (the bound holds span by span).
"""

from __future__ import annotations

import math

import numpy as np


def segments_for(m, tol, max_segments: int, curve: bool = False):
    """Segments over a unit parameter interval for second-derivative bounds ``m`` and tolerances (scalars or arrays).

    A tolerance of 0 (an eye inside a shape's box, for a pixel tolerance) takes ``max_segments``."""
    m, tol = np.asarray(m, np.float64), np.asarray(tol, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.ceil(np.sqrt(m / ((8.0 if curve else 4.0) * tol)))
    n = np.where(m <= 0.0, 1.0, np.where(tol > 0.0, n, float(max_segments)))
    n = np.clip(np.nan_to_num(n, nan=float(max_segments), posinf=float(max_segments)), 1, max_segments).astype(np.int64)
    return int(n) if n.ndim == 0 else n


def bezier_net_bounds(nets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Muu, Muv, Mvv): bounds of ‖S_uu‖, ‖S_uv‖, ‖S_vv‖ of Bézier patches of control nets (..., n+1, m+1, 3)."""
    p = np.asarray(nets, np.float64)
    n, m = p.shape[-3] - 1, p.shape[-2] - 1
    zero = np.zeros(p.shape[:-3])

    def norm_max(a: np.ndarray) -> np.ndarray:
        return np.linalg.norm(a, axis=-1).max(axis=(-1, -2))

    muu = n * (n - 1) * norm_max(np.diff(p, 2, axis=-3)) if n >= 2 else zero
    mvv = m * (m - 1) * norm_max(np.diff(p, 2, axis=-2)) if m >= 2 else zero
    muv = n * m * norm_max(np.diff(np.diff(p, axis=-3), axis=-2)) if n and m else zero
    return muu, muv, mvv


def bezier_patch_segments(nets: np.ndarray, tol, max_segments: int) -> np.ndarray:
    """(..., 2) segments (nu, nv) of each patch of nets (..., n+1, m+1, 3) at tolerances ``tol`` (scalar or (...))."""
    muu, muv, mvv = bezier_net_bounds(nets)
    return np.stack([np.asarray(segments_for(muu + muv, tol, max_segments)), np.asarray(segments_for(mvv + muv, tol, max_segments))], -1)


def open_uniform_knots(n_points: int, degree: int) -> np.ndarray:
    """The clamped (open) uniform knot vector on [0, 1]: degree+1 zeros, the inner knots evenly, degree+1 ones."""
    inner = n_points - degree - 1
    return np.concatenate([np.zeros(degree + 1), np.arange(1, inner + 1) / (inner + 1), np.ones(degree + 1)])


def derivative_points(points: np.ndarray, degree: int, knots: np.ndarray, axis: int = 0) -> np.ndarray:
    """Control points of a B-spline's derivative along ``axis`` (degree − 1, knots without the end ones)."""
    p = np.moveaxis(np.asarray(points, np.float64), axis, 0)
    span = knots[degree + 1 : degree + len(p)] - knots[1 : len(p)]
    shape = (-1,) + (1,) * (p.ndim - 1)
    d = degree * (p[1:] - p[:-1]) / np.where(span > 0, span, 1.0).reshape(shape)
    return np.moveaxis(d, 0, axis)


def bspline_second_bounds(grid: np.ndarray, pu: int, pv: int) -> tuple[float, float, float]:
    """(Muu, Muv, Mvv) of the open uniform B-spline surface of control grid (nu, nv, 3) and degrees (pu, pv)."""
    g = np.asarray(grid, np.float64)
    ku, kv = open_uniform_knots(g.shape[0], pu), open_uniform_knots(g.shape[1], pv)

    def norm_max(a: np.ndarray) -> float:
        return float(np.linalg.norm(a, axis=-1).max()) if a.size else 0.0

    muu = mvv = muv = 0.0
    if pu >= 2:
        d1 = derivative_points(g, pu, ku, 0)
        muu = norm_max(derivative_points(d1, pu - 1, ku[1:-1], 0))
    if pv >= 2:
        d1 = derivative_points(g, pv, kv, 1)
        mvv = norm_max(derivative_points(d1, pv - 1, kv[1:-1], 1))
    if pu >= 1 and pv >= 1:
        muv = norm_max(derivative_points(derivative_points(g, pu, ku, 0), pv, kv, 1))
    return muu, muv, mvv


def spans_rounded(n: int, spans: int, max_segments: int) -> int:
    """``n`` rounded up to a multiple of the knot spans, at most the largest multiple within max_segments (and >= spans)."""
    top = max(spans, (max_segments // spans) * spans)
    return int(min(max(spans, math.ceil(n / spans) * spans), top))


def bspline_surface_segments(grid: np.ndarray, pu: int, pv: int, tol: float, max_segments: int) -> tuple[int, int]:
    muu, muv, mvv = bspline_second_bounds(grid, pu, pv)
    g = np.asarray(grid)
    nu = segments_for(muu + muv, tol, max_segments)
    nv = segments_for(mvv + muv, tol, max_segments)
    return spans_rounded(int(nu), g.shape[0] - pu, max_segments), spans_rounded(int(nv), g.shape[1] - pv, max_segments)


def bezier_pieces(points: np.ndarray, degree: int) -> np.ndarray:
    """(k, degree + 1, 3) control points of the pieces of a Bézier chain (pieces share end points: len = degree·k + 1)."""
    p = np.asarray(points, np.float64)
    k = (len(p) - 1) // degree
    return p[np.arange(k)[:, None] * degree + np.arange(degree + 1)[None, :]]


def bezier_curve_segments(points: np.ndarray, degree: int, tol: float, max_segments: int) -> list[int]:
    """Segments of each Bézier piece of a chain."""
    pieces = bezier_pieces(points, degree)
    if degree < 2:
        return [1] * len(pieces)
    m = degree * (degree - 1) * np.linalg.norm(np.diff(pieces, 2, axis=1), axis=-1).max(axis=1)
    return np.atleast_1d(segments_for(m, tol, max_segments, curve=True)).tolist()


def bspline_curve_segments(points: np.ndarray, degree: int, tol: float, max_segments: int) -> int:
    p = np.asarray(points, np.float64)
    knots = open_uniform_knots(len(p), degree)
    m = 0.0
    if degree >= 2:
        d2 = derivative_points(derivative_points(p, degree, knots), degree - 1, knots[1:-1])
        m = float(np.linalg.norm(d2, axis=-1).max())
    return spans_rounded(int(segments_for(m, tol, max_segments, curve=True)), len(p) - degree, max_segments)


def world_tolerance(tol: float, matrix: np.ndarray) -> float:
    """The object-space tolerance that keeps a world-space one under an affine ``matrix`` (its largest stretch)."""
    s = float(np.linalg.svd(np.asarray(matrix, np.float64)[:3, :3], compute_uv=False).max())
    return tol / s if s > 0 else tol


def pixel_tolerance(pixels: float, points_world: np.ndarray, eye, per_distance: float, constant: float = 0.0):
    """World units that ``pixels`` of the film span at the distance of the nearest point of the points' bounding box.

    A pixel at distance d spans ``per_distance·d + constant`` world units (a pinhole camera's
    2·d·tan(fov_y/2)/height; an orthographic camera's film height / height, whatever d); the
    nearest point of the box (a Bézier or B-spline lies in its control points' hull, so in
    their box) gives the smallest, the safe one. An eye inside the box gives 0 (the
    shape is then cut at ``max_segments``). ``points_world``: (k, 3) for one shape (a (1,)
    result), or (shapes, ..., 3) for one tolerance per shape."""
    p = np.asarray(points_world, np.float64)
    p = p.reshape(p.shape[0], -1, 3) if p.ndim > 2 else p.reshape(1, -1, 3)  # (shapes, points, 3)
    e = np.asarray(eye, np.float64)
    nearest = np.clip(e, p.min(1), p.max(1))
    d = np.linalg.norm(nearest - e, axis=-1)
    return pixels * (per_distance * d + constant)
