"""B-spline surfaces: the Cox–de Boor basis on open uniform knots (de Boor 1972; Piegl & Tiller, The NURBS Book, ch. 2).

    Nᵢ,₀(t) = 1 if tᵢ <= t < tᵢ₊₁ else 0
    Nᵢ,ₚ(t) = (t − tᵢ)/(tᵢ₊ₚ − tᵢ) Nᵢ,ₚ₋₁(t) + (tᵢ₊ₚ₊₁ − t)/(tᵢ₊ₚ₊₁ − tᵢ₊₁) Nᵢ₊₁,ₚ₋₁(t)   (0/0 = 0)

with the last span closed at t = 1, so the clamped ends interpolate the corner
control points. The derivative is N'ᵢ,ₚ = p Nᵢ,ₚ₋₁/(tᵢ₊ₚ − tᵢ) − p Nᵢ₊₁,ₚ₋₁/(tᵢ₊ₚ₊₁ − tᵢ₊₁).
S(u, v) = Σ Nᵢ,ₚ(u) Nⱼ,q(v) Pᵢⱼ on a grid is two matrix products, as for Bézier
patches; the normal is ∂S/∂u × ∂S/∂v.
"""

from __future__ import annotations

import numpy as np

from service.scene.tessellation_bounds import open_uniform_knots

from .grid import grid_triangles, unit_normals


def _ratio(num: np.ndarray, den: float) -> np.ndarray:
    return num / den if den > 0 else np.zeros_like(num)


def basis(n_points: int, degree: int, t: np.ndarray, knots: np.ndarray | None = None) -> np.ndarray:
    """(len(t), n_points) values Nᵢ,ₚ(t) by the Cox–de Boor recursion (vectorised over t)."""
    k = open_uniform_knots(n_points, degree) if knots is None else knots
    t = np.asarray(t, np.float64)
    n0 = len(k) - 1
    b = ((k[:-1] <= t[:, None]) & (t[:, None] < k[1:])).astype(np.float64)
    last = int(np.nonzero(k[:-1] < k[1:])[0][-1])  # the last non-empty span takes t = its end
    b[t >= k[last + 1], :] = 0.0
    b[t >= k[last + 1], last] = 1.0
    for p in range(1, degree + 1):
        nb = np.zeros((len(t), n0 - p))
        for i in range(n0 - p):
            nb[:, i] = _ratio(t - k[i], k[i + p] - k[i]) * b[:, i] + _ratio(k[i + p + 1] - t, k[i + p + 1] - k[i + 1]) * b[:, i + 1]
        b = nb
    return b


def basis_derivative(n_points: int, degree: int, t: np.ndarray) -> np.ndarray:
    """(len(t), n_points) values of dNᵢ,ₚ/dt."""
    k = open_uniform_knots(n_points, degree)
    t = np.asarray(t, np.float64)
    if degree == 0:
        return np.zeros((len(t), n_points))
    low = basis(n_points + 1, degree - 1, t, knots=k)  # Nᵢ,ₚ₋₁ on the same knots: one more function
    out = np.zeros((len(t), n_points))
    for i in range(n_points):
        a, c = k[i + degree] - k[i], k[i + degree + 1] - k[i + 1]
        out[:, i] = (degree * low[:, i] / a if a > 0 else 0.0) - (degree * low[:, i + 1] / c if c > 0 else 0.0)
    return out


def grid_evaluate(grid: np.ndarray, pu: int, pv: int, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(S, ∂S/∂u, ∂S/∂v) on the grid u × v, arrays (len(u), len(v), 3)."""
    g = np.asarray(grid, np.float64)
    bu, bv = basis(g.shape[0], pu, u), basis(g.shape[1], pv, v)
    du, dv = basis_derivative(g.shape[0], pu, u), basis_derivative(g.shape[1], pv, v)
    s = np.einsum("ai,bj,ijc->abc", bu, bv, g)
    su = np.einsum("ai,bj,ijc->abc", du, bv, g)
    sv = np.einsum("ai,bj,ijc->abc", bu, dv, g)
    return s, su, sv


def tessellate_surface(grid: np.ndarray, pu: int, pv: int, nu: int, nv: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, triangles, normals, uvs) of the surface on an nu × nv grid (`bspline_surface_segments`)."""
    u, v = np.linspace(0.0, 1.0, nu + 1), np.linspace(0.0, 1.0, nv + 1)
    s, su, sv = grid_evaluate(grid, pu, pv, u, v)
    n, bad = unit_normals(su, sv)
    if bad.any():  # a collapsed row of the grid: the normal just inside
        shrink = 1.0 - 2e-4
        _, su2, sv2 = grid_evaluate(grid, pu, pv, 0.5 + (u - 0.5) * shrink, 0.5 + (v - 0.5) * shrink)
        n[bad] = unit_normals(su2, sv2)[0][bad]
    uu, vv = np.meshgrid(u, v, indexing="ij")
    return s.reshape(-1, 3), grid_triangles(nu, nv), n.reshape(-1, 3), np.stack([uu.ravel(), vv.ravel()], 1)
