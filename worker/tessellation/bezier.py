"""Bézier patches (Farin, Curves and Surfaces for CAGD, ch. 4 and 14: Bernstein form, de Casteljau).

A patch of degree (n, m) has a control net P of (n + 1) × (m + 1) points:

    S(u, v) = Σᵢ Σⱼ Bᵢⁿ(u) Bⱼᵐ(v) Pᵢⱼ,   Bᵢⁿ(t) = C(n, i) tⁱ (1 − t)ⁿ⁻ⁱ   (Bernstein form)

evaluated here in Bernstein form (matrices of basis values, so a whole grid is
two matrix products) and, as the reference the tests compare it with, by de
Casteljau's repeated linear interpolation. The exact normal is the cross
product of the partial derivatives, ∂S/∂u = n Σ Bᵢⁿ⁻¹(u) Bⱼᵐ(v) (Pᵢ₊₁ⱼ − Pᵢⱼ)
(and likewise in v). Where a net row collapses to a point (the Utah teapot's
lid and bottom), ∂S/∂u × ∂S/∂v is zero on that edge; the normal there is taken a
little inside the patch, where it is defined and tends to the edge's limit.

`tessellate_patches` cuts each patch into a uniform grid whose step the
tolerance decides in closed form (`service.scene.tessellation_bounds.bezier_patch_segments`,
which the contract's triangle count uses too).
"""

from __future__ import annotations

from math import comb

import numpy as np

from .grid import grid_triangles, unit_normals


def bernstein(n: int, t: np.ndarray) -> np.ndarray:
    """(len(t), n + 1) Bernstein basis values Bᵢⁿ(t)."""
    t = np.asarray(t, np.float64)[:, None]
    i = np.arange(n + 1)
    coef = np.array([comb(n, k) for k in i], np.float64)
    return coef * t**i * (1.0 - t) ** (n - i)


def bernstein_derivative(n: int, t: np.ndarray) -> np.ndarray:
    """(len(t), n + 1) values of d Bᵢⁿ / dt = n (Bᵢ₋₁ⁿ⁻¹ − Bᵢⁿ⁻¹)."""
    t = np.asarray(t, np.float64)
    if n == 0:
        return np.zeros((len(t), 1))
    low = bernstein(n - 1, t)
    pad = np.zeros((len(t), 1))
    return n * (np.concatenate([pad, low], 1) - np.concatenate([low, pad], 1))


def bernstein_surface(net: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """S(u, v) at paired parameters (k,) × (k,) → (k, 3), in Bernstein form."""
    p = np.asarray(net, np.float64)
    bu, bv = bernstein(p.shape[0] - 1, u), bernstein(p.shape[1] - 1, v)
    return np.einsum("ki,kj,ijc->kc", bu, bv, p)


def de_casteljau_surface(net: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """S(u, v) at paired parameters by de Casteljau: lerp the rows in u down to one point each, then that column in v."""
    p = np.broadcast_to(np.asarray(net, np.float64), (len(u), *np.shape(net))).copy()
    u = np.asarray(u, np.float64)[:, None, None, None]
    while p.shape[1] > 1:
        p = (1.0 - u) * p[:, :-1] + u * p[:, 1:]
    q = p[:, 0]
    v = np.asarray(v, np.float64)[:, None, None]
    while q.shape[1] > 1:
        q = (1.0 - v) * q[:, :-1] + v * q[:, 1:]
    return q[:, 0]


def grid_evaluate(net: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(S, ∂S/∂u, ∂S/∂v) on the grid u × v: arrays (len(u), len(v), 3)."""
    p = np.asarray(net, np.float64)
    n, m = p.shape[0] - 1, p.shape[1] - 1
    bu, bv = bernstein(n, u), bernstein(m, v)
    du, dv = bernstein_derivative(n, u), bernstein_derivative(m, v)
    s = np.einsum("ai,bj,ijc->abc", bu, bv, p)
    su = np.einsum("ai,bj,ijc->abc", du, bv, p)
    sv = np.einsum("ai,bj,ijc->abc", bu, dv, p)
    return s, su, sv


def patch_normals(net: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unit ∂S/∂u × ∂S/∂v on the grid u × v; on a degenerate edge, the normal 10⁻⁴ inside the patch."""
    _, su, sv = grid_evaluate(net, u, v)
    n, bad = unit_normals(su, sv)
    if bad.any():
        uu, vv = np.meshgrid(u, v, indexing="ij")
        shrink = 1.0 - 2e-4
        ui, vi = 0.5 + (uu[bad] - 0.5) * shrink, 0.5 + (vv[bad] - 0.5) * shrink
        p = np.asarray(net, np.float64)
        bu, bv = bernstein(p.shape[0] - 1, ui), bernstein(p.shape[1] - 1, vi)
        du, dv = bernstein_derivative(p.shape[0] - 1, ui), bernstein_derivative(p.shape[1] - 1, vi)
        su2 = np.einsum("ki,kj,ijc->kc", du, bv, p)
        sv2 = np.einsum("ki,kj,ijc->kc", bu, dv, p)
        n[bad] = unit_normals(su2, sv2)[0]
    return n


def tessellate_patch(net: np.ndarray, nu: int, nv: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, triangles, normals, uvs) of one patch on an nu × nv grid."""
    u, v = np.linspace(0.0, 1.0, nu + 1), np.linspace(0.0, 1.0, nv + 1)
    s, _, _ = grid_evaluate(net, u, v)
    normals = patch_normals(net, u, v)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    return s.reshape(-1, 3), grid_triangles(nu, nv), normals.reshape(-1, 3), np.stack([uu.ravel(), vv.ravel()], 1)


def tessellate_patches(nets: np.ndarray, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """All patches (k, n+1, m+1, 3), patch i on a grid of segments[i] = (nu, nv) (`bezier_patch_segments`):
    one mesh (vertices, triangles, normals, uvs); each patch's (u, v) runs over [0, 1]²."""
    vs, fs, ns, uvs = [], [], [], []
    base = 0
    for net, (nu, nv) in zip(nets, np.asarray(segments, np.int64).reshape(-1, 2), strict=True):
        v, f, n, uv = tessellate_patch(net, int(nu), int(nv))
        vs.append(v)
        fs.append(f + base)
        ns.append(n)
        uvs.append(uv)
        base += len(v)
    return np.concatenate(vs), np.concatenate(fs), np.concatenate(ns), np.concatenate(uvs)
