"""Refit a built BVH to moved geometry: the same tree over the primitives' new positions.

A sequence whose shapes move between frames (a transform track, a sphere's
centre) gives each frame new world-space vertices but the same primitives: the
same triangles, spheres and parallelogram pairs, in the same order
(`topology_key`). Such a frame does not need a new tree. `refit_bvh` keeps the
source tree's node order, child references, leaf codes and the primitive order
of every leaf, and computes again, in C (worker/bvh/_refit.c, one pass, no
Python per node):

* every lane's primitive data from the new vertices, exactly as the builder
  writes it (triangle v0, e1, e2; parallelogram p0, e1, e2 and closure slack;
  sphere centre, radius and tolerance base), so a static primitive's lanes come
  out bit for bit as they were and a moved one's as a build would write them;
* every child box bottom-up: a leaf's as the union of its primitives' boxes (the
  builder's boxes: a triangle's vertex bounds, a parallelogram's four corners, a
  sphere's centre ± radius rounded outward), an inner child's as the union of its
  own children's (nodes are visited last to first: children have larger indices).

So the refit tree bounds the new geometry exactly as tightly as a build's boxes
bound their primitives, and a ray finds the same closest hit in it as in a
rebuilt tree: the primitive tests see the same numbers, only the order in which
the leaves are visited differs. Refitting geometry that did not move gives the
source's buffers bit for bit.

What it cannot keep is the tree's quality: the build chose its splits for the
old positions, and a shape that travels far or turns makes the old groupings'
boxes grow and overlap. `sah_cost` measures a tree in the builder's own units (a
node test 1, a leaf packet ``packet_cost``, each weighted by its box's area
relative to the root's); the worker rebuilds when a refit tree's cost exceeds the
last built tree's by ``bvh_refit_max_sah_ratio`` (worker/resident_geometry.py).

Record lanes (the sphere tree's ellipsoids, moving spheres, moving triangles'
segments, disks) are refit when the caller gives the new frame's sphere-tree input
(``lanes``: worker/bvh/build.py `sphere_tree_input`, the builder's own): each record
lane keeps its lane words (the offset of its record) and takes its box from the
builder's boxes of the new frame, and the record words after the packets are
written again (`record_words`, in the builder's order), so a moving triangle's
segment has the record and the box a build of the frame would give it. Without
``lanes`` a tree with record lanes is refused (ValueError). The worker refits the
frames whose only record lanes are moving triangles' (worker/render.py); the others
build.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field

import numpy as np

from ..zero_copy import aligned_empty
from .build import BVH, EMPTY_REF, PACKET_COST, SphereTreeInput
from .ellipsoids import record_words

try:
    from . import _refit
except ImportError:  # not compiled (an old build of the package): every frame builds, as before refits
    _refit = None  # type: ignore[assignment]

AVAILABLE = _refit is not None


def topology_key(triangles: np.ndarray, spheres: np.ndarray, parallelograms: np.ndarray, moving_triangles=None) -> str:
    """What a refit needs to be the same between two frames: the number of triangles and spheres
    and the parallelogram pairs (which triangles are intersected as one primitive), and which
    triangles move while the shutter is open and over how many time steps (``moving_triangles``:
    worker/bvh/moving_triangles.py MovingTriangles; their segments are the sphere tree's record
    lanes). Two frames with the same key have trees that fit each other's primitives; their
    positions may differ."""
    pairs = np.ascontiguousarray(np.asarray(parallelograms).reshape(-1, 2), np.int32)
    h = hashlib.sha256(
        f"triangles {len(np.asarray(triangles).reshape(-1, 9))} spheres {len(np.asarray(spheres).reshape(-1, 4))}\n".encode()
    )
    h.update(pairs.data.cast("B") if pairs.size else b"")
    if moving_triangles is not None and len(moving_triangles):
        index = np.ascontiguousarray(moving_triangles.index, np.int64)
        h.update(f"moving triangles {len(index)} steps {len(moving_triangles.times)}\n".encode())
        h.update(index.data.cast("B"))
        h.update(np.ascontiguousarray(moving_triangles.times, np.float64).data.cast("B"))
    return h.hexdigest()


@dataclass
class Refitted:
    """A refit tree and where it differs from its source (for a device that uploads only that)."""

    bvh: BVH
    prim_spans: np.ndarray  # (k, 2) int64 [start, end) float ranges of bvh.prims that differ from the source's
    node_spans: np.ndarray  # (k, 2) int64, the same for bvh.nodes
    stats: dict = field(default_factory=dict)

    @property
    def changed_floats(self) -> int:
        """Floats of the two buffers that differ from the source's."""
        return int((self.prim_spans[:, 1] - self.prim_spans[:, 0]).sum() + (self.node_spans[:, 1] - self.node_spans[:, 0]).sum())


def _f32(a, tail: int, what: str) -> np.ndarray:
    out = np.ascontiguousarray(np.asarray(a, np.float32).reshape(-1, tail))
    if not np.isfinite(out).all():
        raise ValueError(f"{what} contain non-finite values")
    return out


def refit_bvh(
    nodes: np.ndarray,
    prims: np.ndarray,
    root: int,
    packet_width: int,
    triangles,
    spheres,
    stats: dict | None = None,
    lanes: SphereTreeInput | None = None,
) -> Refitted:
    """The tree (``nodes``, ``prims``, ``root``: a build's, or a refit's) over ``triangles`` (n, 3, 3)
    and ``spheres`` (m, 4): the same primitives as the tree's, in the same order, at new positions.
    ``lanes``: the new frame's sphere-tree input (worker/bvh/build.py `sphere_tree_input`), for a tree
    with record lanes (its spheres, boxes and records replace ``spheres``). The output arrays are new
    (aligned for the device); the sources are not changed. ``stats``: the source's statistics, carried
    over. ValueError for a tree that is not a builder's (a child reference out of order, a primitive id
    out of range, record words of another size) or that has record lanes and no ``lanes``."""
    if _refit is None:
        raise ValueError("the compiled refit worker/bvh/_refit.c is not built (pip install -e .)")
    t0 = time.perf_counter()
    tris = _f32(triangles, 9, "triangles")
    boxes = None
    words = np.zeros(0, np.float32)
    if lanes is not None and lanes.boxes is not None:
        sph = _f32(lanes.spheres, 4, "spheres")
        boxes = _f32(lanes.boxes, 6, "sphere boxes")
        words = record_words(*lanes.records)[0]
    else:
        sph = _f32(spheres, 4, "spheres")
    src_nodes = np.ascontiguousarray(nodes, np.float32).reshape(-1) if root >= 0 else np.zeros(0, np.float32)
    src_prims = np.ascontiguousarray(prims, np.float32).reshape(-1) if root != EMPTY_REF else np.zeros(0, np.float32)
    packets = src_prims.size - words.size  # the record words follow the packets
    if packets < 0 or packets % (2 * packet_width):
        raise ValueError("refit: the tree's record words are not the new frame's (another set of record lanes)")
    new_nodes = aligned_empty(src_nodes.size, np.float32)
    new_prims = aligned_empty(src_prims.size, np.float32)
    out = _refit.refit(src_nodes, src_prims[:packets], int(root), int(packet_width), tris, sph, new_nodes, new_prims[:packets], boxes)
    prim_spans = np.frombuffer(out.pop("prim_spans"), np.int64).reshape(-1, 2)
    if words.size:
        new_prims[packets:] = words
        if not np.array_equal(words.view(np.int32), src_prims[packets:].view(np.int32)):
            prim_spans = np.concatenate([prim_spans, [[packets, src_prims.size]]]).astype(np.int64)
    node_spans = np.frombuffer(out.pop("node_spans"), np.int64).reshape(-1, 2)
    seconds = time.perf_counter() - t0
    out["refit_seconds"] = seconds
    bvh = BVH(
        nodes=new_nodes, prims=new_prims, root=int(root), packet_width=int(packet_width), build_seconds=seconds, stats={**(stats or {})}
    )
    bvh.stats["refit"] = out
    return Refitted(bvh=bvh, prim_spans=prim_spans, node_spans=node_spans, stats=out)


def sah_cost(nodes: np.ndarray, root: int, packet_width: int, packet_cost: float = PACKET_COST) -> float:
    """The SAH cost of a tree in the builder's units: the root's test, plus every child's box area
    relative to the root's times 1 for a node and ``packet_cost`` per packet for a leaf. The
    expected cost of a ray through the root box, as the build's collapse estimates it; comparable
    between a refit tree and a build of the same geometry."""
    if _refit is None:
        raise ValueError("the compiled refit worker/bvh/_refit.c is not built (pip install -e .)")
    n = np.ascontiguousarray(nodes, np.float32).reshape(-1) if root >= 0 else np.zeros(0, np.float32)
    return float(_refit.sah_cost(n, int(root), int(packet_width), float(packet_cost)))
