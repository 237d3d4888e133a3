"""Catmull-Clark subdivision of a triangle and quad mesh (Catmull & Clark 1978; DeRose, Kass & Truong 1998:
the boundary and crease rules).

One level, for a mesh of vertices P, faces (triangles and quads, counter-clockwise):

* face point    F = the mean of the face's corners;
* edge point    E = (P₀ + P₁ + F_a + F_b) / 4 for an edge between faces a and b;
                    the midpoint (P₀ + P₁) / 2 for a boundary or crease edge;
* vertex point  P' = (F̄ + 2 R̄ + (n − 3) P) / n for an interior vertex of valence n,
                    F̄ the mean of its faces' points, R̄ the mean of its edges' midpoints;
                    on a boundary or crease (two sharp edges, to a and b): (a + 6P + b) / 8,
                    the cubic B-spline curve rule; with three or more sharp edges, a
                    corner: P stays; with one, the smooth rule (a dart).

Each face of k corners becomes k quads (corner, next edge point, face point,
previous edge point), so after the first level the mesh is all quads and every
later level multiplies the faces by 4. The new vertex array is the vertex
points (vertex i stays vertex i), then the edge points, then the face points.
Crease edges (pairs of vertex indices) stay sharp: each level splits a crease
into its two halves. (u, v), when the mesh has them, are subdivided with the
same rules as the positions (they are one more pair of coordinates).

After many levels a vertex tends to the limit surface, whose point for an
interior vertex of valence n, all faces quads, is
(n² P + 4 Σ eᵢ + Σ fᵢ) / (n (n + 5)) (eᵢ its edge neighbours, fᵢ the quads'
opposite corners): `limit_position`, what the tests compare with.

The final quads are cut into two triangles each along their (corner,
face point) diagonal; vertex normals are the area-weighted means of the
faces' normals.
"""

from __future__ import annotations

import numpy as np

from .terrain import vertex_normals


class NonManifold(ValueError):
    """An edge is shared by more than two faces (or twice in the same direction)."""


def _sums(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """(n, d): the rows of ``values`` summed by ``index`` (np.bincount per column; np.add.at is many times slower)."""
    return np.stack([np.bincount(index, weights=values[:, c], minlength=n) for c in range(values.shape[1])], 1)


def _half_edges(faces: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(from, to, face index, corner index) of every half-edge; faces: arrays (f, k) for k = 3, 4."""
    frm, to, fid, cid = [], [], [], []
    base = 0
    for f in faces:
        k = f.shape[1]
        frm.append(f.ravel())
        to.append(np.roll(f, -1, axis=1).ravel())
        fid.append(np.repeat(np.arange(len(f)) + base, k))
        cid.append(np.tile(np.arange(k), len(f)))
        base += len(f)
    return np.concatenate(frm), np.concatenate(to), np.concatenate(fid), np.concatenate(cid)


def edges_of(faces: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(edges (e, 2) sorted pairs, edge of each half-edge, faces per edge); raises NonManifold."""
    frm, to, _, _ = _half_edges(faces)
    n = int(max(frm.max(initial=0), to.max(initial=0))) + 1
    lo, hi = np.minimum(frm, to), np.maximum(frm, to)
    # one int64 key per vertex pair (a 1-D unique is many times faster than np.unique(axis=0))
    keys, inverse, counts = np.unique(lo * n + hi, return_inverse=True, return_counts=True)
    edges = np.stack([keys // n, keys % n], 1)
    inverse = inverse.ravel()
    if counts.size and counts.max() > 2:
        a, b = edges[int(np.argmax(counts))]
        raise NonManifold(f"edge ({a}, {b}) is shared by {int(counts.max())} faces; Catmull-Clark needs at most two")
    if len(np.unique(frm * n + to)) != len(frm):
        raise NonManifold("two faces run along an edge in the same direction (inconsistent winding)")
    return edges, inverse, counts


def subdivide_once(
    points: np.ndarray, faces: list[np.ndarray], creases: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One Catmull-Clark level: (points, quads (f, 4), creases (c, 2)). ``points`` may carry extra columns (uv)."""
    p = np.asarray(points, np.float64)
    nv = len(p)
    frm, to, fid, cid = _half_edges(faces)
    nf = int(fid.max()) + 1 if fid.size else 0
    edges, he_edge, counts = edges_of(faces)
    ne = len(edges)
    # face points
    corners = np.bincount(fid, minlength=nf).astype(np.float64)
    fp = _sums(fid, p[frm], nf) / corners[:, None]
    # sharp edges: boundary (one face) and creases
    sharp = counts == 1
    if creases is not None and len(creases):
        c = np.sort(np.asarray(creases, np.int64), axis=1)
        keys = edges[:, 0] * nv + edges[:, 1]
        sharp |= np.isin(keys, c[:, 0] * nv + c[:, 1])
    # edge points
    mid = 0.5 * (p[edges[:, 0]] + p[edges[:, 1]])
    face_sum = _sums(he_edge, fp[fid], ne)
    ep = np.where(sharp[:, None], mid, 0.5 * mid + 0.5 * face_sum / np.maximum(counts, 1)[:, None])  # (P0 + P1 + Fa + Fb) / 4
    # vertex points: smooth rule
    valence = np.bincount(edges.ravel(), minlength=nv).astype(np.float64)
    n_faces = np.bincount(frm, minlength=nv).astype(np.float64)
    f_sum = _sums(frm, fp[fid], nv)
    r_sum = _sums(edges.ravel(), np.repeat(mid, 2, axis=0), nv)
    n = np.maximum(valence, 1.0)[:, None]
    f_bar = f_sum / np.maximum(n_faces, 1.0)[:, None]
    vp = (f_bar + 2.0 * r_sum / n + (n - 3.0) * p) / n
    # sharp rules
    n_sharp = np.bincount(edges[sharp].ravel(), minlength=nv)
    se = edges[sharp]
    nb_sum = _sums(se.ravel(), p[se[:, ::-1].ravel()], nv)  # each sharp edge adds the other end to both ends
    crease_v = n_sharp == 2
    vp[crease_v] = (6.0 * p[crease_v] + nb_sum[crease_v]) / 8.0
    corner = n_sharp >= 3
    vp[corner] = p[corner]
    isolated = valence == 0
    vp[isolated] = p[isolated]
    new_points = np.concatenate([vp, ep, fp])
    # new quads: per half-edge (corner c of face f): (P_c, E(c, c+1), F_f, E(c-1, c))
    order = np.lexsort((cid, fid))  # half-edges by face, then corner
    frm, he_edge, fid, cid = frm[order], he_edge[order], fid[order], cid[order]
    k = np.bincount(fid, minlength=nf)[fid]
    start = np.concatenate([[0], np.cumsum(np.bincount(fid, minlength=nf))[:-1]])[fid]
    prev = start + (cid - 1) % k
    quads = np.stack([frm, nv + he_edge, nv + ne + fid, nv + he_edge[prev]], 1)
    new_creases = np.zeros((0, 2), np.int64)
    if creases is not None and len(creases):
        inner = np.nonzero(sharp & (counts == 2))[0]
        new_creases = np.concatenate([np.stack([edges[inner, 0], nv + inner], 1), np.stack([nv + inner, edges[inner, 1]], 1)])
    return new_points, quads, new_creases


def subdivide(
    points: np.ndarray, faces: list[np.ndarray], levels: int, creases: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | list[np.ndarray]]:
    """``levels`` Catmull-Clark levels: (points, quads). Zero levels: the faces as they are (a list)."""
    quads = None
    for _ in range(levels):
        points, quads, creases = subdivide_once(points, faces, creases)
        faces = [quads]
    return np.asarray(points, np.float64), (quads if quads is not None else faces)


def quads_to_triangles(quads: np.ndarray) -> np.ndarray:
    """Each quad (a, b, c, d) as (a, b, c), (a, c, d)."""
    q = np.asarray(quads, np.int64)
    return np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])


def limit_position(points: np.ndarray, quads: np.ndarray, vertex: int) -> np.ndarray:
    """The limit point of an interior vertex of an all-quad mesh: (n² P + 4 Σ eᵢ + Σ fᵢ) / (n (n + 5))."""
    q = np.asarray(quads, np.int64)
    p = np.asarray(points, np.float64)
    rows, cols = np.nonzero(q == vertex)
    n = len(rows)
    e = q[rows, (cols + 1) % 4]  # each quad's next corner: every edge neighbour once (interior vertex)
    f = q[rows, (cols + 2) % 4]
    return (n * n * p[vertex] + 4.0 * p[e].sum(0) + p[f].sum(0)) / (n * (n + 5))


def subdivide_mesh(
    vertices,
    triangles,
    quads,
    levels: int,
    uvs: np.ndarray | None = None,
    creases: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """(vertices, triangles, normals, uvs or None) of the mesh after ``levels`` Catmull-Clark levels
    (vertices (n, 3), triangles (t, 3) and quads (q, 4): arrays or lists, either faces None)."""
    faces = [np.asarray(f, np.int64).reshape(-1, k) for f, k in ((triangles, 3), (quads, 4)) if f is not None and len(f)]
    pts = np.asarray(vertices, np.float64)
    if uvs is not None:
        pts = np.concatenate([pts, np.asarray(uvs, np.float64)], 1)
    pts, out = subdivide(pts, faces, levels, creases)
    if isinstance(out, list):
        tris = np.concatenate([f if f.shape[1] == 3 else quads_to_triangles(f) for f in out])
    else:
        tris = quads_to_triangles(out)
    v = pts[:, :3]
    return v, tris, vertex_normals(v, tris), (pts[:, 3:5] if uvs is not None else None)
