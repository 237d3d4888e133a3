"""Curves as thin geometry (hair, cables): Bézier chains or B-splines swept into tubes or ribbons.

The centre line is sampled at the segment counts of
`service.scene.tessellation_bounds` (a Bézier chain piece by piece, a B-spline
uniformly with the grid on its knots) and then

* ``tube``: a circle of radius width/2 with ``sides`` vertices swept along it,
  in the plane normal to the tangent. The circle's frame is rotation-minimising
  (Wang et al.'s double reflection), so a tube does not twist where a Frenet
  frame would flip; the ends are open. 2·sides triangles per segment; the
  vertex normals point radially out.
* ``ribbon``: a flat strip of the given width across the curve. ``facing:
  camera`` turns the strip towards the scene's camera at each sample (the
  width along tangent × (eye − point)), ``facing: normal`` keeps it
  perpendicular to a fixed ``normal`` (the width along tangent × normal).
  2 triangles per segment; the vertex normals are the strip's.
"""

from __future__ import annotations

import numpy as np

from service.scene.tessellation_bounds import bezier_pieces

from . import bspline
from .bezier import bernstein, bernstein_derivative


def centre_line(points: np.ndarray, basis: str, degree: int, segments: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """(positions, tangents) of the curve's samples: ``segments`` per Bézier piece (one entry for a B-spline), sum + 1 samples."""
    p = np.asarray(points, np.float64)
    if basis == "bspline":
        t = np.linspace(0.0, 1.0, segments[0] + 1)
        return bspline.basis(len(p), degree, t) @ p, bspline.basis_derivative(len(p), degree, t) @ p
    pieces = bezier_pieces(p, degree)
    n = np.asarray(segments, np.int64)
    # every piece's samples at t = i / n_k, i = 0 .. n_k, the shared end point once (the first piece keeps its t = 0)
    piece = np.repeat(np.arange(len(n)), n + 1)
    first = np.repeat(np.cumsum(n + 1) - (n + 1), n + 1)
    t = (np.arange(len(piece)) - first) / n[piece]
    keep = (t > 0) | (piece == 0)
    piece, t = piece[keep], t[keep]
    pos = np.einsum("si,sic->sc", bernstein(degree, t), pieces[piece])
    tan = np.einsum("si,sic->sc", bernstein_derivative(degree, t), pieces[piece])
    return pos, tan


def _unit(a: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    length = np.linalg.norm(a, axis=-1, keepdims=True)
    return np.where(length > 1e-12, a / np.where(length > 1e-12, length, 1.0), fallback)


def _tangents(pos: np.ndarray, tan: np.ndarray) -> np.ndarray:
    """Unit tangents; where the derivative vanishes (a repeated control point), the chord's direction."""
    chord = np.gradient(pos, axis=0) if len(pos) > 1 else np.zeros_like(pos)
    return _unit(tan, _unit(chord, np.array([1.0, 0.0, 0.0])))


def rotation_minimising_frames(pos: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(k, 3) unit normals r of a rotation-minimising frame (double reflection; one step per sample)."""
    helper = np.eye(3)[int(np.argmin(np.abs(t[0])))]
    r = np.zeros_like(pos)
    r[0] = _unit(np.cross(t[0], helper), helper)
    for i in range(len(pos) - 1):
        v1 = pos[i + 1] - pos[i]
        c1 = v1 @ v1
        if c1 < 1e-300:
            r[i + 1] = r[i]
            continue
        rl = r[i] - (2.0 / c1) * (v1 @ r[i]) * v1
        tl = t[i] - (2.0 / c1) * (v1 @ t[i]) * v1
        v2 = t[i + 1] - tl
        c2 = v2 @ v2
        r[i + 1] = rl - (2.0 / c2) * (v2 @ rl) * v2 if c2 > 1e-300 else rl
    return r


def tube(pos: np.ndarray, tan: np.ndarray, radius: float, sides: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t = _tangents(pos, tan)
    r = rotation_minimising_frames(pos, t)
    b = np.cross(t, r)
    a = 2.0 * np.pi * np.arange(sides) / sides
    normals = np.cos(a)[None, :, None] * r[:, None, :] + np.sin(a)[None, :, None] * b[:, None, :]  # (k, sides, 3)
    vertices = pos[:, None, :] + radius * normals
    k = len(pos)
    i, j = np.meshgrid(np.arange(k - 1), np.arange(sides), indexing="ij")
    a0 = (i * sides + j).ravel()
    a1 = (i * sides + (j + 1) % sides).ravel()
    b0, b1 = a0 + sides, a1 + sides
    # around the tube r → b is counter-clockwise about t; (a0, a1, b1) faces outward
    tris = np.concatenate([np.stack([a0, a1, b1], 1), np.stack([a0, b1, b0], 1)])
    s = np.linspace(0.0, 1.0, k)
    uvs = np.stack(np.broadcast_arrays(s[:, None], (np.arange(sides) / sides)[None, :]), -1).reshape(-1, 2)
    return vertices.reshape(-1, 3), tris, normals.reshape(-1, 3), uvs


def ribbon(pos: np.ndarray, tan: np.ndarray, width: float, towards: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A strip whose width runs along tangent × towards (``towards``: (3,) or per sample (k, 3))."""
    t = _tangents(pos, tan)
    towards = np.broadcast_to(np.asarray(towards, np.float64), pos.shape)
    fallback = np.cross(t, np.eye(3)[int(np.argmin(np.abs(t[0])))])
    side = _unit(np.cross(t, towards), _unit(fallback, np.array([0.0, 0.0, 1.0])))
    normal = np.cross(side, t)  # in the plane of t and towards, facing it
    k = len(pos)
    vertices = np.stack([pos - 0.5 * width * side, pos + 0.5 * width * side], 1).reshape(-1, 3)
    a0 = 2 * np.arange(k - 1)
    # corners (a0: left, a0+1: right, a0+2, a0+3 next): (−side, +side, +t) are counter-clockwise about side × t
    tris = np.concatenate([np.stack([a0, a0 + 1, a0 + 3], 1), np.stack([a0, a0 + 3, a0 + 2], 1)])
    s = np.linspace(0.0, 1.0, k)
    uvs = np.stack([np.repeat(s, 2), np.tile([0.0, 1.0], k)], 1)
    return vertices, tris, np.repeat(normal, 2, axis=0), uvs
