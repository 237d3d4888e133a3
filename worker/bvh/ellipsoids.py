"""Ellipsoids in the sphere tree of the BVH (kernels/layout/bvh.py: ELLIPSOID).

An ellipsoid is a sphere of the scene whose transform scales unevenly:
x = c + A u, |u| = 1, A the 3x3 part of the shape's matrix times the radius. It
is built into the sphere tree like any sphere, over its exact box, and its lanes
in the leaf packets are then marked (radius < 0, NaN centre, the offset of its
record in the tolbase row) so that kernels/geometry/ellipsoid_intersector.cl
intersects it in object space; the records follow the tree's packets in prims.

The exact axis-aligned box of c + A·(unit sphere): along axis i, the support
of the sphere in the direction A^T e_i is |A^T e_i| = sqrt(sum_j A_ij^2), so
the box is c ± (the row norms of A), rounded outward to float32.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kernels.layout import bvh as layout

from .moving_triangles import leaf_packets

REC_WORDS = len(layout.ELLIPSOID.rows)
_ROW = {name: i for i, name in enumerate(layout.ELLIPSOID.rows)}


@dataclass
class Ellipsoids:
    """Which spheres are ellipsoids (``index`` into the sphere array) and their maps:
    ``centre`` (k, 3) and ``matrix`` (k, 3, 3) with x = centre + matrix @ u, |u| = 1."""

    index: np.ndarray
    centre: np.ndarray
    matrix: np.ndarray

    @classmethod
    def none(cls) -> Ellipsoids:
        return cls(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3, 3)))

    def __len__(self) -> int:
        return len(self.index)

    def half_extents(self) -> np.ndarray:
        """(k, 3): the box's half size along x, y, z, sqrt(sum_j A_ij^2)."""
        return np.sqrt((np.asarray(self.matrix, np.float64) ** 2).sum(axis=2))

    def boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi), each (k, 3) float32, rounded outward so that they hold the float ellipsoid."""
        c, e = np.asarray(self.centre, np.float64), self.half_extents()
        lo = (c - e * (1 + 1e-6)).astype(np.float32)
        hi = (c + e * (1 + 1e-6)).astype(np.float32)
        return np.nextafter(lo, np.float32(-np.inf)), np.nextafter(hi, np.float32(np.inf))

    def records(self) -> np.ndarray:
        """(k, REC_WORDS) float32: centre, A^-1 row-major, tolerance base (the unit sphere's
        r (r + |c|) in object units: 1 + |c|_inf ||A^-1||, for the rounding of o - c)."""
        rec = np.zeros((len(self), REC_WORDS), np.float32)
        if not len(self):
            return rec
        inv = np.linalg.inv(np.asarray(self.matrix, np.float64))
        rec[:, _ROW["c_x"] : _ROW["c_x"] + 3] = self.centre
        rec[:, _ROW["m00"] : _ROW["m00"] + 9] = inv.reshape(-1, 9)
        norm = np.linalg.norm(inv, ord=2, axis=(1, 2))
        rec[:, _ROW["tolbase"]] = 1.0 + np.abs(np.asarray(self.centre, np.float64)).max(axis=1) * norm
        return rec


@dataclass
class MovingSpheres:
    """The spheres that move while the shutter is open (``index`` into the sphere array): their centres
    ``centres`` (K, k, 3) and radii ``radii`` (K, k) at the shutter's K time steps ``times`` (K,) (fractions of
    the shutter, 0 .. 1), linear from one step to the next. Each sphere is K - 1 segment primitives of the sphere
    tree: the sphere's own lane holds its first segment, `later_segments` are appended. ``maps`` (K, k, 3, 3) or
    None: the moving ellipsoids' maps A at every step (x = c + A u, |u| = 1; linear between steps, as the centres),
    ``mapped`` (k,) which spheres are ellipsoids (the others' maps are not read)."""

    index: np.ndarray
    centres: np.ndarray
    radii: np.ndarray
    times: np.ndarray
    maps: np.ndarray | None = None
    mapped: np.ndarray | None = None

    @classmethod
    def none(cls) -> MovingSpheres:
        return cls(np.zeros(0, np.int64), np.zeros((2, 0, 3)), np.zeros((2, 0)), np.array([0.0, 1.0]))

    @classmethod
    def two_steps(cls, index, c0, r0, c1, r1) -> MovingSpheres:
        """Spheres moving linearly from (c0, r0) at the shutter's open to (c1, r1) at its close."""
        return cls(
            np.asarray(index, np.int64), np.stack([c0, c1]).astype(np.float64), np.stack([r0, r1]).astype(np.float64), np.array([0.0, 1.0])
        )

    def __len__(self) -> int:
        return len(self.index)

    @property
    def c0(self) -> np.ndarray:
        return self.centres[0]

    @property
    def c1(self) -> np.ndarray:
        return self.centres[-1]

    def _mapped(self) -> np.ndarray:
        return np.zeros(len(self), bool) if self.mapped is None or self.maps is None else np.asarray(self.mapped, bool)

    def segment_boxes(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """The union of the boxes at segment j's two steps (it bounds the sphere at every time between, the
        motion being linear there; an ellipsoid's box half size |A(s)^T e_i| is convex in s), rounded outward
        to float32."""
        c0, c1 = self.centres[j], self.centres[j + 1]
        e0 = np.repeat(np.asarray(self.radii[j], np.float64)[:, None], 3, axis=1)
        e1 = np.repeat(np.asarray(self.radii[j + 1], np.float64)[:, None], 3, axis=1)
        mapped = self._mapped()
        if mapped.any():
            assert self.maps is not None
            e0[mapped] = np.sqrt((np.asarray(self.maps[j], np.float64)[mapped] ** 2).sum(axis=2))
            e1[mapped] = np.sqrt((np.asarray(self.maps[j + 1], np.float64)[mapped] ** 2).sum(axis=2))
        slack = 1e-6 * np.maximum(e0, e1).max(axis=1, keepdims=True)
        lo = np.minimum(c0 - e0, c1 - e1) - slack
        hi = np.maximum(c0 + e0, c1 + e1) + slack
        return np.nextafter(lo.astype(np.float32), np.float32(-np.inf)), np.nextafter(hi.astype(np.float32), np.float32(np.inf))

    def boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """The first segment's boxes (the spheres' own lanes)."""
        return self.segment_boxes(0)

    def segment_records(self, j: int) -> np.ndarray:
        """(k, words) float32 (kernels/layout/bvh.py: MOVING_SPHERE; MOVING_ELLIPSOID's words where any sphere is an
        ellipsoid) of segment j: the centre at its first step, the displacement to its second, both radii, its time
        interval and the sphere's index; an ellipsoid's maps at both steps, mapped 1 and the tolerance base of the
        unit-sphere test in object space (as a still ellipsoid's, with the largest |A^-1| of the ends and the middle)."""
        mapped = self._mapped()
        words = len(layout.MOVING_ELLIPSOID.rows) if mapped.any() else REC_WORDS
        rec = np.zeros((len(self), words), np.float32)
        if not len(self):
            return rec
        w = {name: i for i, name in enumerate(layout.MOVING_ELLIPSOID.rows)}
        c0, c1, r0, r1 = self.centres[j], self.centres[j + 1], self.radii[j], self.radii[j + 1]
        rec[:, w["c_x"] : w["c_x"] + 3] = c0
        rec[:, w["d_x"] : w["d_x"] + 3] = np.asarray(c1, np.float64) - c0
        rec[:, w["r0"]], rec[:, w["r1"]] = r0, r1
        r = np.maximum(r0, r1)
        reach = np.maximum(np.abs(c0).max(axis=1), np.abs(c1).max(axis=1))
        rec[:, w["tolbase"]] = r * (r + reach)
        rec[:, w["t_lo"] : w["t_lo"] + 3] = segment_interval(self.times, j)
        rec[:, w["id"]] = np.asarray(self.index, np.int32).view(np.float32)
        rec[:, w["kind"]] = layout.LANE_RECORDS["LANE_MOVING_SPHERE"]
        if mapped.any():
            assert self.maps is not None
            a0, a1 = np.asarray(self.maps[j], np.float64)[mapped], np.asarray(self.maps[j + 1], np.float64)[mapped]
            rec[mapped, w["mapped"]] = 1.0
            rec[mapped, w["a00"] : w["a00"] + 9] = a0.reshape(-1, 9)
            rec[mapped, w["da00"] : w["da00"] + 9] = (a1 - a0).reshape(-1, 9)
            inverse = max_inverse_norm(a0, a1)
            rec[mapped, w["tolbase"]] = 1.0 + reach[mapped] * inverse
        return rec

    def records(self) -> np.ndarray:
        """The first segment's records (the spheres' own lanes)."""
        return self.segment_records(0)

    def later_segments(self) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray] | None:
        """(boxes (lo, hi), records) of segments 1 .. K - 2 of every sphere (segment-major), the sphere tree's
        appended primitives; None with two steps."""
        if len(self.times) <= 2 or not len(self):
            return None
        segments = range(1, len(self.times) - 1)
        boxes = [self.segment_boxes(j) for j in segments]
        lo, hi = np.concatenate([b[0] for b in boxes]), np.concatenate([b[1] for b in boxes])
        return (lo, hi), np.concatenate([self.segment_records(j) for j in segments])


def max_inverse_norm(a0: np.ndarray, a1: np.ndarray) -> np.ndarray:
    """(k,) the largest spectral norm of A(s)^-1 over s in {0, 1/2, 1}, A(s) = a0 + s (a1 - a0), each (k, 3, 3): the
    chord of a turn shrinks A in the middle (by cos(θ / 2) for a turn of θ)."""
    out = np.zeros(len(a0))
    for s in (0.0, 0.5, 1.0):
        a = a0 + s * (a1 - a0)
        out = np.maximum(out, 1.0 / np.linalg.svd(a, compute_uv=False).min(axis=1))
    return out


def segment_interval(times: np.ndarray, j: int) -> np.ndarray:
    """(t_lo, t_hi, 1 / (t_hi - t_lo)) float32 of segment j of the steps ``times``: a ray at time u is in it where
    t_lo <= u < t_hi (as float32: consecutive segments share their bound, so every u is in exactly one) and at
    (u - t_lo) / (t_hi - t_lo) of it. The last segment's t_hi is 2: every u >= its t_lo (u < 1) is in it."""
    lo, hi = np.float32(times[j]), np.float32(times[j + 1])
    width = float(hi) - float(lo)
    return np.array([lo, hi if j + 2 < len(times) else np.float32(2.0), np.float32(1.0 / width)], np.float32)


def sphere_boxes(spheres: np.ndarray, *specials: Ellipsoids | MovingSpheres) -> np.ndarray:
    """(m, 6) float32 boxes (lo, hi) of all spheres for the builder: centre ± r, rounded
    outward as the builder rounds a sphere's, and the special lanes' own boxes."""
    s = np.asarray(spheres, np.float32).reshape(-1, 4)
    r = np.abs(s[:, 3:4])
    boxes = np.concatenate([np.nextafter(s[:, :3] - r, np.float32(-np.inf)), np.nextafter(s[:, :3] + r, np.float32(np.inf))], axis=1)
    for special in specials:
        lo, hi = special.boxes()
        boxes[special.index, :3], boxes[special.index, 3:] = lo, hi
    return np.ascontiguousarray(boxes, np.float32)


@dataclass
class RecordLanes:
    """Sphere-tree primitives (``index`` into the builder's sphere array) that are record lanes, and their
    records (``records``: one row of words each, of any width), e.g. moving triangles (worker/bvh/moving_triangles.py)."""

    index: np.ndarray
    rows: np.ndarray

    def __len__(self) -> int:
        return len(self.index)

    def records(self) -> np.ndarray:
        return self.rows


def record_words(*specials: Ellipsoids | MovingSpheres | RecordLanes) -> tuple[np.ndarray, np.ndarray]:
    """(every special's records, one after the other: the words a tree's prims hold after its packets, float32;
    each record's width) in `mark_ellipsoid_lanes`' order (a refit writes them again: worker/bvh/refit.py)."""
    parts = [np.asarray(sp.records(), np.float32) for sp in specials]
    if not parts:
        return np.zeros(0, np.float32), np.zeros(0, np.int64)
    widths = np.concatenate([np.full(len(r), r.shape[1], np.int64) for r in parts])
    return np.concatenate([r.ravel() for r in parts]), widths


def mark_ellipsoid_lanes(
    nodes: np.ndarray, prims: np.ndarray, root: int, packet_width: int, *specials: Ellipsoids | MovingSpheres | RecordLanes
) -> np.ndarray:
    """prims with the special spheres' lanes (ellipsoids, moving spheres, other record lanes) of every sphere
    leaf marked and their records appended (each special's records may have their own width)."""
    from .build import LEAF_SPH, ROW_SPH_C, ROW_SPH_ID, ROW_SPH_RADIUS, ROW_SPH_TOLBASE

    index = np.concatenate([np.asarray(sp.index, np.int64) for sp in specials]) if specials else np.zeros(0, np.int64)
    if not len(index):
        return prims
    records, widths = record_words(*specials)
    starts = np.cumsum(widths) - widths  # each record's first word after the tree's packets
    out = np.concatenate([np.asarray(prims, np.float32), records])
    first_record = len(prims)
    slot = np.full(int(index.max()) + 1, -1, np.int64)
    slot[index] = np.arange(len(index))
    W = packet_width
    base = leaf_packets(nodes, root, W, (LEAF_SPH,))[0][:, None]  # every sphere packet, (P, 1)
    lane = np.arange(W)[None, :]
    ids = out[base + ROW_SPH_ID * W + lane].view(np.int32)
    k = np.where((ids >= 0) & (ids < len(slot)), slot[np.clip(ids, 0, len(slot) - 1)], -1)
    hit = k >= 0
    where = np.broadcast_to(base, k.shape)[hit], np.broadcast_to(lane, k.shape)[hit]
    for a in range(3):
        out[where[0] + (ROW_SPH_C + a) * W + where[1]] = np.nan  # the sphere test never hits it
    out[where[0] + ROW_SPH_RADIUS * W + where[1]] = -1.0
    delta = (first_record + starts[k[hit]] - where[0]).astype(np.int32)
    out[where[0] + ROW_SPH_TOLBASE * W + where[1]] = delta.view(np.float32)
    return out
