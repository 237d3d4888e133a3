"""Regular (u, v) grids of a parametric surface as indexed triangles.

A grid of (nu + 1) × (nv + 1) samples, vertex (i, j) at index i·(nv + 1) + j,
becomes 2·nu·nv triangles, each cell (i, j)–(i+1, j)–(i+1, j+1) and
(i, j)–(i+1, j+1)–(i, j+1): counter-clockwise about ∂S/∂u × ∂S/∂v.
"""

from __future__ import annotations

import numpy as np


def grid_triangles(nu: int, nv: int, base: int = 0) -> np.ndarray:
    """(2·nu·nv, 3) int64 indices of the grid's triangles, offset by ``base``."""
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = (i * (nv + 1) + j).ravel()
    b, c, d = a + nv + 1, a + nv + 2, a + 1
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]) + base


def unit_normals(su: np.ndarray, sv: np.ndarray, fallback: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(unit ∂S/∂u × ∂S/∂v, mask of the samples where the cross product vanishes)."""
    n = np.cross(su, sv)
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    scale = max(float(np.abs(su).max(initial=0.0)), float(np.abs(sv).max(initial=0.0)), 1e-300)
    bad = length[..., 0] <= 1e-9 * scale * scale
    n = n / np.where(length > 0, length, 1.0)
    if fallback is not None:
        n[bad] = fallback[bad]
    return n, bad
