"""Disks in the sphere tree of the BVH (kernels/layout/bvh.py: DISK; kernels/geometry/disk_intersector.cl).

A disk is the points c + x a + y b, x² + y² ≤ 1 (c its centre, a and b its half-axes in world space:
the shape's map of the unit disk in z = 0). Its shading data are those of the triangle
A = (c − a − b, c + a − b, c + a + b) of its bounding square, which worker/scene_compile.py writes
with the square's other half B = (c − a − b, c + a + b, c − a + b); neither is in the triangle tree
(``triangle_ids``): the disk is one primitive of the sphere tree over the exact box of its
ellipse, a record lane whose hit reports triangle A.

The exact axis-aligned box of c + x a + y b over the unit disk: along axis i the support of the
disk is sqrt(a_i² + b_i²), so the box is c ± that, rounded outward to float32.

A disk that moves while the shutter is open (worker/motion_blur.py: moving_disks) has its (c, a, b) at the
shutter's K time steps, linear from one to the next, as its square's triangles move: it is K - 1 segment lanes,
each over the union of its exact boxes at the segment's two steps (the support c_i(s) ± |(a_i(s), b_i(s))| is
affine ± convex in s, so the ends bound it in between), each with a MOVING_DISK record of its time interval.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kernels.layout import bvh as layout

from .ellipsoids import segment_interval

REC_WORDS = len(layout.DISK.rows)
MOVING_REC_WORDS = len(layout.MOVING_DISK.rows)
_W = {name: i for i, name in enumerate(layout.MOVING_DISK.rows)}


def exact_boxes(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi), each (k, 3) float64: the exact boxes of the ellipses c + x a + y b, widened by a relative 1e-6."""
    c = np.asarray(c, np.float64)
    half = np.sqrt(np.asarray(a, np.float64) ** 2 + np.asarray(b, np.float64) ** 2)
    slack = 1e-6 * (np.abs(c).max(axis=1, initial=0.0) + half.max(axis=1, initial=0.0))[:, None]
    return c - half - slack, c + half + slack


def _outward(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.nextafter(lo.astype(np.float32), np.float32(-np.inf)), np.nextafter(hi.astype(np.float32), np.float32(np.inf))


@dataclass
class Disks:
    """The scene's disks: ``triangles`` (k, 2) the ids of the triangles A and B of each one's bounding
    square, ``centre``, ``a``, ``b`` (k, 3) float64 world space, A = (c − a − b, c + a − b, c + a + b).

    Under an open shutter ``moving`` (k,) bool says which move, ``times`` (K,) the shutter's time steps (fractions
    0 .. 1) and ``motion`` (K, k, 3, 3) every disk's (c, a, b) at each step (the still ones' rows are not read).
    A still disk is one lane; a moving one K - 1 segment lanes, after the still ones (`boxes` and `records` in the
    same order)."""

    triangles: np.ndarray
    centre: np.ndarray
    a: np.ndarray
    b: np.ndarray
    moving: np.ndarray | None = None
    times: np.ndarray | None = None
    motion: np.ndarray | None = None

    @classmethod
    def none(cls) -> Disks:
        return cls(np.zeros((0, 2), np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))

    def __len__(self) -> int:
        return len(self.triangles)

    def _moving(self) -> np.ndarray:
        if self.moving is None or self.motion is None or self.times is None:
            return np.zeros(len(self), bool)
        return np.asarray(self.moving, bool)

    def n_moving(self) -> int:
        return int(self._moving().sum())

    def triangle_ids(self) -> np.ndarray:
        """Every triangle the disks stand for (A and B of each): they leave the triangle tree."""
        return np.asarray(self.triangles, np.int64).reshape(-1)

    def boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi), each (lanes, 3) float32: the still disks' exact boxes, then each segment's (segment by segment)
        of the moving ones, the union of its exact boxes at its two steps; widened by a relative 1e-6 and rounded
        outward."""
        still = ~self._moving()
        boxes = [exact_boxes(np.asarray(self.centre)[still], np.asarray(self.a)[still], np.asarray(self.b)[still])]
        boxes += [self.segment_boxes(j) for j in range(self._segments())]
        return _outward(np.concatenate([lo for lo, _ in boxes]), np.concatenate([hi for _, hi in boxes]))

    def _segments(self) -> int:
        return len(self.times) - 1 if self.times is not None and self._moving().any() else 0

    def segment_boxes(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) float64 (moving disks, 3): the union of the exact boxes at segment j's two steps."""
        assert self.motion is not None
        m = np.asarray(self.motion, np.float64)[:, self._moving()]
        lo0, hi0 = exact_boxes(*(m[j, :, q] for q in range(3)))
        lo1, hi1 = exact_boxes(*(m[j + 1, :, q] for q in range(3)))
        return np.minimum(lo0, lo1), np.maximum(hi0, hi1)

    def normals(self) -> np.ndarray:
        """(k, 3) float64: the unit normal a × b / |a × b| (the side triangle A's winding faces)."""
        n = np.cross(np.asarray(self.a, np.float64), np.asarray(self.b, np.float64))
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def areas(self) -> np.ndarray:
        """(k,) float64: π |a × b|, the ellipse's area."""
        return np.pi * np.linalg.norm(np.cross(np.asarray(self.a, np.float64), np.asarray(self.b, np.float64)), axis=1)

    def records(self) -> np.ndarray:
        """(lanes, REC_WORDS) float32 (MOVING_REC_WORDS where any disk moves), in `boxes`' order: centre, unit normal,
        the dual vectors gx = (b × n) / (a × b).n and gy = (n × a) / (a × b).n (so that gx.(x a + y b) = x,
        gy.(x a + y b) = y), triangle A's id, the kind; a moving disk's segment also moving 1, its (c, a, b) at the
        segment's first step and their changes to its second, its time interval."""
        moving = self._moving()
        words = MOVING_REC_WORDS if moving.any() else REC_WORDS
        a, b = np.asarray(self.a, np.float64), np.asarray(self.b, np.float64)
        rec = np.zeros((len(self), words), np.float32)
        if len(self):
            n = self.normals()
            det = np.einsum("ij,ij->i", np.cross(a, b), n)[:, None]
            rec[:, _W["c_x"] : _W["c_x"] + 3] = self.centre
            rec[:, _W["n_x"] : _W["n_x"] + 3] = n
            rec[:, _W["gx_x"] : _W["gx_x"] + 3] = np.cross(b, n) / det
            rec[:, _W["gy_x"] : _W["gy_x"] + 3] = np.cross(n, a) / det
            rec[:, _W["id"]] = np.asarray(self.triangles, np.int64)[:, 0].astype(np.int32).view(np.float32)
            rec[:, _W["kind"]] = layout.LANE_RECORDS["LANE_DISK"]
        out = [rec[~moving]]
        for j in range(self._segments()):
            assert self.motion is not None and self.times is not None
            seg = rec[moving].copy()
            m = np.asarray(self.motion, np.float64)[:, moving]  # (K, km, 3, 3)
            seg[:, _W["moving"]] = 1.0
            for q, name in enumerate(("c", "a", "b")):
                seg[:, _W[f"{name}0_x"] : _W[f"{name}0_x"] + 3] = m[j, :, q]
                seg[:, _W[f"d{name}_x"] : _W[f"d{name}_x"] + 3] = m[j + 1, :, q] - m[j, :, q]
            seg[:, _W["t_lo"] : _W["t_lo"] + 3] = segment_interval(np.asarray(self.times, np.float64), j)
            out.append(seg)
        return np.concatenate(out)

    @staticmethod
    def bounding_spheres(boxes: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """(k, 4) float32: a sphere around each box, the builder's sphere input (only the boxes are used)."""
        lo, hi = (x.astype(np.float64) for x in boxes)
        return np.concatenate([0.5 * (lo + hi), 0.5 * np.linalg.norm(hi - lo, axis=1)[:, None]], axis=1).astype(np.float32)
