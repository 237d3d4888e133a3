"""Per-vertex tangents for normal maps, computed at load in the MikkTSpace convention.

A normal map's x runs along the surface's +u direction and its y along +v; the
tangent frame at a vertex is (T, B, N) with T the unit tangent along +u
orthogonal to the shading normal N, and B = w · (N × T), w = ±1 the handedness
(glTF's TANGENT and Blender's MikkTSpace export use the same form). This module
computes them with numpy from a triangle soup, following MikkTSpace's
(Mikkelsen 2008, "Simulation of wrinkled surfaces revisited") standard per-vertex
accumulation, not its reference code:

1. per triangle, the tangent and bitangent from the uv derivatives: with edges
   e1 = p1 − p0, e2 = p2 − p0 and their uv differences (du1, dv1), (du2, dv2),
   T_f = (e1 dv2 − e2 dv1) / r, B_f = (e2 du1 − e1 du2) / r, r = du1 dv2 − du2 dv1;
2. per corner, T_f projected into the plane of the corner's normal and
   normalised, weighted by the triangle's angle at that corner (MikkTSpace's
   weighting), summed over the corners that share a vertex: corners share one
   when their position, normal, (u, v) and uv orientation (sign of r) are equal,
   so a mirrored uv island (the other handedness) and a uv seam keep their own;
3. per vertex, Gram–Schmidt against N (T = normalize(T − N (N·T))) and the
   sign w = sign((N × T) · ΣB_f).

A triangle with no uv area (r = 0) adds nothing; a vertex left without a tangent
gets any unit vector orthogonal to N (its normal map tilts in an arbitrary but
fixed direction: a mesh without uvs should not be normal mapped).
"""

from __future__ import annotations

import numpy as np


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    ok = n[..., 0] > 1e-20
    return np.where(n > 1e-20, v / np.where(n > 1e-20, n, 1.0), 0.0), ok


def any_orthogonal(n: np.ndarray) -> np.ndarray:
    """A unit vector orthogonal to each unit row of n."""
    a = np.where(np.abs(n[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    return _unit(a - n * np.sum(a * n, axis=-1, keepdims=True))[0]


def corner_angles(p: np.ndarray) -> np.ndarray:
    """(n, 3) the angle of each triangle (n, 3, 3) at each of its corners."""
    out = np.zeros(p.shape[:2])
    for k in range(3):
        a, _ = _unit(p[:, (k + 1) % 3] - p[:, k])
        b, _ = _unit(p[:, (k + 2) % 3] - p[:, k])
        out[:, k] = np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0))
    return out


def vertex_tangents(triangles: np.ndarray, normals: np.ndarray | None, uvs: np.ndarray) -> np.ndarray:
    """(n, 3, 4) float32: per corner of the (n, 3, 3) triangles the unit tangent (xyz) and the
    bitangent sign w (B = w N × T). normals: (n, 3, 3) per-corner shading normals, or None (the
    faces' geometric normals); uvs: (n, 3, 2)."""
    p = np.asarray(triangles, np.float64).reshape(-1, 3, 3)
    uv = np.asarray(uvs, np.float64).reshape(-1, 3, 2)
    face_n, _ = _unit(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))
    n = np.repeat(face_n[:, None], 3, axis=1) if normals is None else _unit(np.asarray(normals, np.float64).reshape(-1, 3, 3))[0]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    r = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    has_uv = np.abs(r) > 1e-20
    inv = np.where(has_uv, 1.0 / np.where(has_uv, r, 1.0), 0.0)[:, None]
    tf = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * inv
    bf = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * inv
    # per corner: T_f in the corner normal's plane, unit, weighted by the corner's angle
    t_c = tf[:, None, :] - n * np.sum(tf[:, None, :] * n, axis=-1, keepdims=True)
    t_c, _ = _unit(t_c)
    w = corner_angles(p) * has_uv[:, None]
    b_c, _ = _unit(bf)
    # the corners that share a vertex: equal position, normal, uv and uv orientation
    key = np.concatenate([p, n, uv, np.repeat(np.sign(r)[:, None, None], 3, axis=1)], axis=-1).reshape(-1, 9)
    _, vid = np.unique(np.round(key, 7), axis=0, return_inverse=True)
    vid = vid.reshape(-1)
    n_v = int(vid.max()) + 1 if vid.size else 0
    t_sum = np.zeros((n_v, 3))
    b_sum = np.zeros((n_v, 3))
    np.add.at(t_sum, vid, (t_c * w[..., None]).reshape(-1, 3))
    np.add.at(b_sum, vid, np.repeat(b_c[:, None], 3, axis=1).reshape(-1, 3) * w.reshape(-1, 1))
    nc = n.reshape(-1, 3)
    t = t_sum[vid]
    t = t - nc * np.sum(t * nc, axis=-1, keepdims=True)  # Gram-Schmidt against the corner's own normal
    t, ok = _unit(t)
    t = np.where(ok[:, None], t, any_orthogonal(nc))
    sign = np.where(np.sum(np.cross(nc, t) * b_sum[vid], axis=-1) < 0.0, -1.0, 1.0)
    out = np.empty((len(p) * 3, 4), np.float32)
    out[:, :3] = t
    out[:, 3] = sign
    return out.reshape(-1, 3, 4)


def transform_tangents(matrix: np.ndarray, tangents: np.ndarray) -> np.ndarray:
    """(k, 4) object-space tangents to world space: xyz by the matrix's linear part (tangents
    are directions on the surface), w negated by a mirroring matrix (N × T changes sign there)."""
    t = np.asarray(tangents, np.float64).reshape(-1, 4)
    m = np.asarray(matrix, np.float64)[:3, :3]
    xyz, _ = _unit(t[:, :3] @ m.T)
    w = np.where(t[:, 3] < 0.0, -1.0, 1.0) * (-1.0 if np.linalg.det(m) < 0 else 1.0)
    return np.concatenate([xyz, w[:, None]], axis=1).astype(np.float32)
