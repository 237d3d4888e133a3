"""Delaunay terrain: a heightfield over scattered survey points (x, y, h).

The points' (x, y) are triangulated by Delaunay (scipy.spatial.Delaunay, Qhull:
no point lies inside any triangle's circumcircle). The ground is the scene's
x–z plane with height along +y (the scenes are y-up): a point (x, y, h) becomes
the vertex (x, h, y), so a map's north (+y) runs along +z. Triangles are wound
counter-clockwise seen from above (+y); vertex normals are the area-weighted
mean of the adjacent triangles' normals; (u, v) is (x, y) normalised to the
points' bounding box.

For n points of which h lie on the convex hull, Delaunay makes 2n − 2 − h
triangles (fewer when points coincide or are collinear), at most 2n − 5: the
bound the contract checks.
"""

from __future__ import annotations

import numpy as np


def triangulate(points: np.ndarray) -> np.ndarray:
    """(k, 3) int64 Delaunay triangles of the (x, y) of ``points``, counter-clockwise in the (x, y) plane."""
    from scipy.spatial import Delaunay

    xy = np.asarray(points, np.float64)[:, :2]
    tri = Delaunay(xy).simplices.astype(np.int64)
    a, b, c = xy[tri[:, 0]], xy[tri[:, 1]], xy[tri[:, 2]]
    cw = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]) < 0
    tri[cw] = tri[cw][:, [0, 2, 1]]
    return tri


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals of an indexed mesh (a vertex of no triangle: +y)."""
    v = vertices[triangles]
    fn = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    corners = triangles.ravel()  # each triangle's normal added to its three corners (bincount: a sum per vertex)
    n = np.stack([np.bincount(corners, weights=np.repeat(fn[:, c], 3), minlength=len(vertices)) for c in range(3)], 1)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(length > 0, n / np.where(length > 0, length, 1.0), [0.0, 1.0, 0.0])


def tessellate_terrain(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, triangles, normals, uvs) of the terrain of (x, y, h) points."""
    p = np.asarray(points, np.float64)
    tri = triangulate(p)
    # (x, y) counter-clockwise seen from +h; in (x, h, y) that is clockwise about +y (x × z = −y): swap.
    tri = tri[:, [0, 2, 1]]
    vertices = np.stack([p[:, 0], p[:, 2], p[:, 1]], 1)
    lo, hi = p[:, :2].min(0), p[:, :2].max(0)
    uvs = (p[:, :2] - lo) / np.where(hi > lo, hi - lo, 1.0)
    return vertices, tri, vertex_normals(vertices, tri), uvs
