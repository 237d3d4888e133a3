"""Triangles that move while the shutter is open, in the sphere tree of the BVH (kernels/layout/bvh.py: MOVING_TRIANGLE).

A moving triangle has K vertex sets, at the shutter's K time steps (``steps``); from one step to the
next each vertex moves linearly (multi-segment linear motion blur). The sphere tree is the BVH's tree
of primitives with boxes of their own (ellipsoids, moving spheres): each of a moving triangle's K - 1
segments is built into it as one more primitive over the union of its boxes at the segment's two
steps, which holds the triangle at every time of the segment (a vertex there is a convex combination
of its two steps, so it lies in the union box), and its lanes are then marked as record lanes whose `MOVING_TRIANGLE` record
kernels/geometry/moving_triangle_intersector.cl intersects at the ray's time. The triangle tree
keeps the static triangles only (``static_tree_input``); their ids are the scene's again after the
build (``restore_triangle_ids``), so every hit names the scene's triangle as before.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from kernels.layout import bvh as layout

REC_WORDS = len(layout.MOVING_TRIANGLE.rows)
_W = {name: i for i, name in enumerate(layout.MOVING_TRIANGLE.rows)}


@dataclass
class MovingTriangles:
    """Which triangles (``index`` into the scene's triangle array) move while the shutter is open, and their
    vertices ``steps`` (K, k, 3, 3) at the shutter's K time steps ``times`` (K,) (fractions of the shutter, 0 .. 1),
    linear from one step to the next. Each triangle is K - 1 segment primitives of the sphere tree (segment-major:
    segment j of triangle i is lane j k + i of `boxes` and `records`)."""

    index: np.ndarray
    steps: np.ndarray
    times: np.ndarray

    @classmethod
    def none(cls) -> MovingTriangles:
        return cls(np.zeros(0, np.int64), np.zeros((2, 0, 3, 3)), np.array([0.0, 1.0]))

    @classmethod
    def two_steps(cls, index: np.ndarray, v0: np.ndarray, v1: np.ndarray) -> MovingTriangles:
        """Triangles moving linearly from ``v0`` at the shutter's open to ``v1`` at its close."""
        return cls(np.asarray(index, np.int64), np.stack([v0, v1]).astype(np.float64), np.array([0.0, 1.0]))

    def __len__(self) -> int:
        return len(self.index)

    def content_key(self) -> str:
        """A digest of which triangles move, their vertices at every step and
        the steps' times: with the frame's geometry key, what a resident BVH of this frame is looked up by."""
        h = hashlib.sha256(np.ascontiguousarray(self.index, np.int64).data.cast("B"))
        h.update(np.ascontiguousarray(self.steps).data.cast("B"))
        h.update(np.ascontiguousarray(self.times, np.float64).data.cast("B"))
        return h.hexdigest()

    @property
    def v0(self) -> np.ndarray:
        return self.steps[0]

    @property
    def v1(self) -> np.ndarray:
        return self.steps[-1]

    def boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi), each (k (K - 1), 3) float32: the union of each segment's boxes at its two steps, widened by a
        relative 1e-6 of its size and position (the device's float32 interpolation of the vertices rounds within it)."""
        steps = np.asarray(self.steps, np.float64)
        a, b = steps[:-1].reshape(-1, 3, 3), steps[1:].reshape(-1, 3, 3)  # every segment's two steps, segment-major
        corners = [a[:, 0], a[:, 1], a[:, 2], b[:, 0], b[:, 1], b[:, 2]]  # element-wise: no small-axis reductions
        lo, hi = corners[0].copy(), corners[0].copy()
        for c in corners[1:]:
            np.minimum(lo, c, out=lo)
            np.maximum(hi, c, out=hi)
        size = np.maximum(np.abs(lo), np.abs(hi))
        slack = 1e-6 * (np.maximum(np.maximum(size[:, 0], size[:, 1]), size[:, 2]) + np.max(hi - lo, axis=1))[:, None]
        lo -= slack
        hi += slack
        return np.nextafter(lo.astype(np.float32), np.float32(-np.inf)), np.nextafter(hi.astype(np.float32), np.float32(np.inf))

    @staticmethod
    def bounding_spheres(boxes: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """(k, 4) float32: a sphere around each of the (lo, hi) ``boxes`` (centre, half diagonal), the builder's
        sphere input (their lanes are then record lanes: only the boxes are used)."""
        lo, hi = (x.astype(np.float64) for x in boxes)
        centre = 0.5 * (lo + hi)
        radius = 0.5 * np.linalg.norm(hi - lo, axis=1)
        return np.concatenate([centre, radius[:, None]], axis=1).astype(np.float32)

    def records(self) -> np.ndarray:
        """(k (K - 1), REC_WORDS) float32 (kernels/layout/bvh.py: MOVING_TRIANGLE): per segment, v0, e1, e2 at its
        first step, their changes to its second, the kind, the triangle's id and the segment's time interval."""
        from .ellipsoids import segment_interval

        segments, n = len(self.times) - 1, len(self)
        rec = np.zeros((segments, n, REC_WORDS), np.float32)
        if not n:
            return rec.reshape(-1, REC_WORDS)
        v = np.asarray(self.steps, np.float32).astype(np.float64)  # (K, n, 3, 3): the device's float32 vertices
        edges = np.stack([v[:, :, 0], v[:, :, 1] - v[:, :, 0], v[:, :, 2] - v[:, :, 0]], 2)  # (K, n, 3: v0 e1 e2, xyz)
        start, change = edges[:-1], edges[1:] - edges[:-1]
        for q, name in enumerate(("v0", "e1", "e2")):
            rec[:, :, _W[f"{name}_x"] : _W[f"{name}_x"] + 3] = start[:, :, q]
            rec[:, :, _W[f"d{name}_x"] : _W[f"d{name}_x"] + 3] = change[:, :, q]
        rec[:, :, _W["t_lo"] : _W["t_lo"] + 3] = np.stack([segment_interval(self.times, j) for j in range(segments)])[:, None, :]
        rec[:, :, _W["kind"]] = layout.LANE_RECORDS["LANE_MOVING_TRIANGLE"]
        rec[:, :, _W["id"]] = np.asarray(self.index, np.int32).view(np.float32)[None, :]
        return rec.reshape(-1, REC_WORDS)


def static_tree_input(n_triangles: int, leaving: np.ndarray, pairs: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """(the scene's ids of the triangles that stay in the triangle tree, the parallelogram pairs among them
    renumbered to their positions in it); ``leaving``: the ids of the triangles that go to the sphere tree
    (moving ones, disks' squares). A parallelogram moves as a whole (both halves are one shape's)."""
    keep = np.ones(n_triangles, bool)
    keep[np.asarray(leaving, np.int64)] = False
    static_ids = np.nonzero(keep)[0]
    if pairs is None or not len(pairs):
        return static_ids, pairs
    both = keep[pairs[:, 0]] & keep[pairs[:, 1]]
    if np.any(both != (keep[pairs[:, 0]] | keep[pairs[:, 1]])):
        raise ValueError("moving triangles: a parallelogram has one moving half and one static half")
    position = np.full(n_triangles, -1, np.int64)
    position[static_ids] = np.arange(len(static_ids))
    kept = position[pairs[both]].astype(np.int32)
    return static_ids, (np.ascontiguousarray(kept) if len(kept) else None)


def leaf_packets(nodes: np.ndarray, root: int, packet_width: int, kinds: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(the first float of every packet of the tree's leaves of the given kinds (each leaf once), its leaf's kind)."""
    from .build import EMPTY_REF, PAR_ROWS, SPH_ROWS, TRI_ROWS

    refs = np.asarray(nodes, np.float32).view(np.int32).reshape(-1, layout.NODE.words)[:, layout.NODE.word("child") :][:, : layout.WIDE]
    refs = np.append(refs.ravel(), np.int32(root))
    refs = np.unique(refs[(refs < 0) & (refs != EMPTY_REF)])
    code = (~refs & 0x7FFFFFFF).astype(np.int64)
    kind = code >> layout.CONSTANTS["LEAF_KIND_SHIFT"]
    sel = np.isin(kind, kinds)
    code, kind = code[sel], kind[sel]
    packets = ((code >> layout.CONSTANTS["LEAF_PACKETS_SHIFT"]) & (layout.CONSTANTS["LEAF_MAX_PACKETS"] - 1)) + 1
    offset = 2 * packet_width * (code & ((1 << layout.CONSTANTS["LEAF_OFFSET_BITS"]) - 1))
    rows = np.choose(kind, [TRI_ROWS, SPH_ROWS, PAR_ROWS])
    first = np.repeat(offset, packets)
    within = np.arange(len(first)) - np.repeat(np.cumsum(packets) - packets, packets)
    return first + within * np.repeat(rows, packets) * packet_width, np.repeat(kind, packets)


def restore_triangle_ids(nodes: np.ndarray, prims: np.ndarray, root: int, packet_width: int, static_ids: np.ndarray) -> np.ndarray:
    """prims with the triangle tree's ids (positions among the static triangles) turned back into the scene's."""
    from .build import LEAF_PAR, LEAF_TRI, ROW_PAR_IDA, ROW_PAR_IDB, ROW_TRI_ID

    out = np.array(prims, np.float32)
    starts, kinds = leaf_packets(nodes, root, packet_width, (LEAF_TRI, LEAF_PAR))
    lanes = np.arange(packet_width)
    ids = np.asarray(static_ids, np.int32)
    for kind, rows in ((LEAF_TRI, (ROW_TRI_ID,)), (LEAF_PAR, (ROW_PAR_IDA, ROW_PAR_IDB))):
        base = starts[kinds == kind]
        for row in rows:
            at = (base[:, None] + row * packet_width + lanes[None, :]).ravel()
            out[at] = ids[out[at].view(np.int32)].view(np.float32)
    return out
