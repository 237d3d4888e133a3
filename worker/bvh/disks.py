"""Disks in the sphere tree of the BVH (kernels/layout/bvh.py: DISK; kernels/geometry/disk_intersector.cl).

A disk is the points c + x a + y b, x² + y² ≤ 1 (c its centre, a and b its half-axes in world space:
the shape's map of the unit disk in z = 0). Its shading data are those of the triangle
A = (c − a − b, c + a − b, c + a + b) of its bounding square, which worker/scene_compile.py writes
with the square's other half B = (c − a − b, c + a + b, c − a + b); neither is in the triangle tree
(``triangle_ids``): the disk is one primitive of the sphere tree over the exact box of its
ellipse, a record lane whose hit reports triangle A.

The exact axis-aligned box of c + x a + y b over the unit disk: along axis i the support of the
disk is sqrt(a_i² + b_i²), so the box is c ± that, rounded outward to float32.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kernels.layout import bvh as layout

REC_WORDS = len(layout.DISK.rows)
_W = {name: i for i, name in enumerate(layout.DISK.rows)}


@dataclass
class Disks:
    """The scene's disks: ``triangles`` (k, 2) the ids of the triangles A and B of each one's bounding
    square, ``centre``, ``a``, ``b`` (k, 3) float64 world space, A = (c − a − b, c + a − b, c + a + b)."""

    triangles: np.ndarray
    centre: np.ndarray
    a: np.ndarray
    b: np.ndarray

    @classmethod
    def none(cls) -> Disks:
        return cls(np.zeros((0, 2), np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))

    def __len__(self) -> int:
        return len(self.triangles)

    def triangle_ids(self) -> np.ndarray:
        """Every triangle the disks stand for (A and B of each): they leave the triangle tree."""
        return np.asarray(self.triangles, np.int64).reshape(-1)

    def boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi), each (k, 3) float32: the ellipse's exact box widened by a relative 1e-6 and rounded outward."""
        c = np.asarray(self.centre, np.float64)
        half = np.sqrt(np.asarray(self.a, np.float64) ** 2 + np.asarray(self.b, np.float64) ** 2)
        slack = 1e-6 * (np.abs(c).max(axis=1, initial=0.0) + half.max(axis=1, initial=0.0))[:, None]
        lo, hi = c - half - slack, c + half + slack
        return np.nextafter(lo.astype(np.float32), np.float32(-np.inf)), np.nextafter(hi.astype(np.float32), np.float32(np.inf))

    def normals(self) -> np.ndarray:
        """(k, 3) float64: the unit normal a × b / |a × b| (the side triangle A's winding faces)."""
        n = np.cross(np.asarray(self.a, np.float64), np.asarray(self.b, np.float64))
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def areas(self) -> np.ndarray:
        """(k,) float64: π |a × b|, the ellipse's area."""
        return np.pi * np.linalg.norm(np.cross(np.asarray(self.a, np.float64), np.asarray(self.b, np.float64)), axis=1)

    def records(self) -> np.ndarray:
        """(k, REC_WORDS) float32: centre, unit normal, the dual vectors gx = (b × n) / (a × b).n and
        gy = (n × a) / (a × b).n (so that gx.(x a + y b) = x, gy.(x a + y b) = y), triangle A's id, the kind."""
        rec = np.zeros((len(self), REC_WORDS), np.float32)
        if not len(self):
            return rec
        a, b = np.asarray(self.a, np.float64), np.asarray(self.b, np.float64)
        n = self.normals()
        det = np.einsum("ij,ij->i", np.cross(a, b), n)[:, None]
        rec[:, _W["c_x"] : _W["c_x"] + 3] = self.centre
        rec[:, _W["n_x"] : _W["n_x"] + 3] = n
        rec[:, _W["gx_x"] : _W["gx_x"] + 3] = np.cross(b, n) / det
        rec[:, _W["gy_x"] : _W["gy_x"] + 3] = np.cross(n, a) / det
        rec[:, _W["id"]] = np.asarray(self.triangles, np.int64)[:, 0].astype(np.int32).view(np.float32)
        rec[:, _W["kind"]] = layout.LANE_RECORDS["LANE_DISK"]
        return rec

    @staticmethod
    def bounding_spheres(boxes: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """(k, 4) float32: a sphere around each box, the builder's sphere input (only the boxes are used)."""
        lo, hi = (x.astype(np.float64) for x in boxes)
        return np.concatenate([0.5 * (lo + hi), 0.5 * np.linalg.norm(hi - lo, axis=1)[:, None]], axis=1).astype(np.float32)
