"""Build the device BVH of a scene's triangles and spheres.

The work happens in the compiled helper ``worker.bvh._build`` (binned SAH in C on
``threads`` pthreads, by default one per core: the top levels bin over slices of
their primitives, the subtrees below them build in parallel; the output is
bit-identical whatever the thread count). It builds a binned-SAH BVH2
over the primitive boxes, collapses it into 8-wide nodes with the optimal SAH
dynamic programme of Ylitie et al. 2017 (a third fewer nodes than greedily
opening the largest child) and writes the two float32 buffers declared in
``kernels/layout/bvh.py`` (the C helper compiles against its generated
``bvh_layout.h``, the kernels against the program prelude):

* ``nodes``: 64 floats (256 bytes) per wide node: the boxes of its 8 children
  as SoA rows ``lo.x, hi.x, lo.y, hi.y, lo.z, hi.z`` (8 floats each), then 8
  child references (int32 bits), then 8 floats of padding;
* ``prims``: leaf packets of ``packet_width`` primitives in SoA rows; a
  triangle packet has 10 rows (v0 xyz, e1 xyz, e2 xyz, id), a parallelogram
  packet 12 rows (p0 xyz, e1 xyz, e2 xyz, id of triangle a, closure slack dk,
  id of triangle b), a sphere packet 6 rows (centre xyz, radius, tolerance
  base, id).

Parallelograms (``pairs``: triangles a = (p0, p1, p2) and b = (p0, p2, p3) of a
planar quad with p2 = p1 + p3 - p0, see worker/geometry.py) are one primitive
each in the triangle tree; a leaf holds one kind (a node that would be a leaf
of both kinds is split by kind).

Child references: ``>= 0`` inner node index; ``EMPTY_REF`` (INT32_MIN) no
child; other negatives ``~code`` are leaves, ``code = kind << 29 |
(packets - 1) << 26 | offset`` with ``offset`` counted in units of 2
``packet_width`` floats (all packets have an even number of rows) and ``kind``
0 for triangles, 1 for spheres, 2 for parallelograms. Triangles (with the
parallelograms) and spheres get separate trees; when both exist node 0 is a
root whose two children are their roots.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

from kernels.layout import bvh as layout

from . import _build
from .disks import Disks
from .ellipsoids import Ellipsoids, MovingSpheres, RecordLanes, mark_ellipsoid_lanes, sphere_boxes
from .moving_triangles import MovingTriangles, restore_triangle_ids, static_tree_input

WIDE = layout.WIDE
NODE_FLOATS = layout.NODE.words
TRI_ROWS = len(layout.TRIANGLE.rows)
SPH_ROWS = len(layout.SPHERE.rows)
PAR_ROWS = len(layout.PARALLELOGRAM.rows)
EMPTY_REF = layout.CONSTANTS["BVH_EMPTY_REF"]
_KIND_SHIFT = layout.CONSTANTS["LEAF_KIND_SHIFT"]
_PACKETS_SHIFT = layout.CONSTANTS["LEAF_PACKETS_SHIFT"]
_OFFSET_BITS = layout.CONSTANTS["LEAF_OFFSET_BITS"]
_MAX_PACKETS = layout.CONSTANTS["LEAF_MAX_PACKETS"]

# Defaults chosen by bench/rays.py measurements (see the module docstring there).
PACKET_WIDTH = 8
MAX_LEAF = 8
BINS = 16
PACKET_COST = 1.0  # SAH cost of a leaf packet relative to a node test
# A tree of at most SMALL_TREE primitives (4 packets) may be a single leaf (the SAH
# decides; max_leaf otherwise forces a node over leaves): the Cornell box's 18
# parallelograms as one leaf of 3 packets instead of a node over 4 leaves made its
# closest-hit queries 1.3x (16-ray packets) and 1.25x (per ray), shadow rays 1.03x
# and 1.65x faster: a node culls little for incoherent rays in a closed room. Larger
# leaves everywhere (max_leaf 16-64) cost 5-7 % on incoherent rays over 200k triangles.
SMALL_TREE = 32
# BVH2 depth cap (median splits take over near it). The kernels' traversal stack
# (64 entries) is overflow-proof for wide trees up to 40 levels deep.
MAX_DEPTH = 38
MAX_WIDE_DEPTH = 40
MAX_THREADS = 64  # the C helper's limit


def default_threads() -> int:
    """One build thread per core this process may run on."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    return max(1, min(MAX_THREADS, n))


@dataclass
class BVH:
    nodes: np.ndarray  # float32, NODE_FLOATS per wide node
    prims: np.ndarray  # float32 leaf packets
    root: int  # child reference of the root (EMPTY_REF: nothing)
    packet_width: int
    build_seconds: float
    stats: dict = field(default_factory=dict)

    @property
    def n_nodes(self) -> int:
        return self.nodes.size // NODE_FLOATS


def _as_f32(a: np.ndarray, shape_tail: tuple[int, ...], what: str) -> np.ndarray:
    a = np.asarray(a)
    if a.size == 0:
        return np.zeros((0,) + shape_tail, np.float32)
    if a.shape[1:] != shape_tail:
        raise ValueError(f"{what} must have shape (n, {', '.join(map(str, shape_tail))}), got {a.shape}")
    a = np.ascontiguousarray(a, dtype=np.float32)
    if not np.isfinite(a).all():
        raise ValueError(f"{what} contain non-finite values")
    return a


@dataclass
class SphereTreeInput:
    """What the builder builds besides the scene's triangles and spheres as they are: ``triangles`` the triangle
    tree's (the static ones; ``static_ids`` their scene ids, None: all), ``pairs`` its parallelograms renumbered,
    ``spheres`` the sphere tree's primitives (the scene's spheres, then a bounding sphere per appended record
    lane), ``boxes`` (m, 6) their boxes or None (the spheres' own), ``records`` the record lanes (ellipsoids,
    moving spheres and triangles, disks; `mark_ellipsoid_lanes`). A refit of a tree with record lanes takes the
    new frame's boxes and records from the same function (worker/bvh/refit.py)."""

    triangles: np.ndarray
    spheres: np.ndarray
    static_ids: np.ndarray | None
    pairs: np.ndarray | None
    boxes: np.ndarray | None
    records: list


def sphere_tree_input(
    tris: np.ndarray,
    sph: np.ndarray,
    pairs: np.ndarray | None,
    ellipsoids: Ellipsoids | None,
    moving_spheres: MovingSpheres | None,
    moving_triangles: MovingTriangles | None,
    disks: Disks | None,
) -> SphereTreeInput:
    """The builder's input of `build_bvh`'s (checked) triangles, spheres and pairs and its special primitives."""
    specials = [x for x in (ellipsoids, moving_spheres) if x is not None and len(x)]
    boxes = sphere_boxes(sph, *specials) if specials else None
    records: list[Ellipsoids | MovingSpheres | RecordLanes] = [*specials]  # the sphere tree's record lanes
    tree_tris, tree_sph, static_ids, pr = tris, sph, None, pairs
    # moving triangles and disks: the static triangles in the triangle tree, these in the sphere tree
    lanes = [x for x in (moving_triangles, disks) if x is not None and len(x)]
    # the later time segments of moving spheres (worker/motion_blur.py: K time steps): appended record lanes too
    later = moving_spheres.later_segments() if moving_spheres is not None and len(moving_spheres) else None
    if lanes or later is not None:
        leaving = [x.triangle_ids() if isinstance(x, Disks) else np.asarray(x.index, np.int64) for x in lanes]
        if leaving:
            static_ids, pr = static_tree_input(len(tris), np.concatenate(leaving), pr)
            tree_tris = np.ascontiguousarray(tris[static_ids])
        lane_boxes = [x.boxes() for x in lanes] + ([later[0]] if later is not None else [])
        lane_records = [x.records() for x in lanes] + ([later[1]] if later is not None else [])
        tree_sph = np.ascontiguousarray(np.concatenate([sph, *(MovingTriangles.bounding_spheres(b) for b in lane_boxes)]))
        base = boxes if boxes is not None else sphere_boxes(sph)
        boxes = np.ascontiguousarray(np.concatenate([base, *(np.concatenate(b, axis=1) for b in lane_boxes)]), np.float32)
        first = len(sph)
        for rows in lane_records:
            records.append(RecordLanes(first + np.arange(len(rows)), rows))
            first += len(rows)
    return SphereTreeInput(tree_tris, tree_sph, static_ids, pr, boxes, records)


def build_bvh(
    triangles: np.ndarray,
    spheres: np.ndarray | None = None,
    *,
    pairs: np.ndarray | None = None,
    packet_width: int = PACKET_WIDTH,
    max_leaf: int = MAX_LEAF,
    bins: int = BINS,
    max_depth: int = MAX_DEPTH,
    packet_cost: float = PACKET_COST,
    small_tree: int = SMALL_TREE,
    threads: int | None = None,
    ellipsoids: Ellipsoids | None = None,
    moving_spheres: MovingSpheres | None = None,
    moving_triangles: MovingTriangles | None = None,
    disks: Disks | None = None,
) -> BVH:
    """The device BVH of ``triangles`` (n, 3, 3) and ``spheres`` (m, 4: centre, radius);
    ``pairs`` (k, 2): triangle indices (a, b) intersected as one parallelogram each
    (checked by worker.geometry.check_parallelograms; here only range and uniqueness).
    ``threads``: build threads (default: the cores this process may use); the result
    does not depend on it. ``ellipsoids``: which spheres are ellipsoids, and their maps
    (worker/bvh/ellipsoids.py: built over their exact boxes, intersected in object space);
    ``moving_spheres``: which move while the shutter is open (over the union of their boxes);
    ``moving_triangles``: which triangles move while the shutter is open, and their ends (they leave the
    triangle tree for the sphere tree's record lanes, over the union of their boxes:
    worker/bvh/moving_triangles.py); ``disks``: the disks, whose bounding squares' triangles leave the
    triangle tree for record lanes of the sphere tree too (worker/bvh/disks.py)."""
    tris = _as_f32(triangles, (3, 3), "triangles")
    sph = _as_f32(spheres if spheres is not None else np.zeros((0, 4), np.float32), (4,), "spheres")
    pr = None
    if pairs is not None and np.size(pairs):
        pr = np.asarray(pairs)
        if pr.ndim != 2 or pr.shape[1] != 2 or not np.issubdtype(pr.dtype, np.integer):
            raise ValueError(f"pairs must be integers of shape (k, 2), got {pr.dtype} {pr.shape}")
        pr = np.ascontiguousarray(pr, dtype=np.int32)
    if not 4 <= max_depth <= MAX_DEPTH:
        raise ValueError(f"max_depth must be in 4..{MAX_DEPTH}")
    n_threads = default_threads() if threads is None else int(threads)
    if not 1 <= n_threads <= MAX_THREADS:
        raise ValueError(f"threads must be in 1..{MAX_THREADS}")
    t0 = time.perf_counter()
    ell = ellipsoids if ellipsoids is not None and len(ellipsoids) else None
    lanes = sphere_tree_input(tris, sph, pr, ell, moving_spheres, moving_triangles, disks)
    tree_tris, tree_sph, static_ids, pr, boxes, records = (
        lanes.triangles,
        lanes.spheres,
        lanes.static_ids,
        lanes.pairs,
        lanes.boxes,
        lanes.records,
    )
    out = _build.build(
        tree_tris, tree_sph, packet_width, max_leaf, bins, max_depth, packet_cost, pr, min(small_tree, 8 * packet_width), n_threads, boxes
    )
    nodes = np.frombuffer(out.pop("nodes"), dtype=np.float32)
    prims = np.frombuffer(out.pop("prims"), dtype=np.float32)
    root = int(out.pop("root"))
    if static_ids is not None:
        prims = restore_triangle_ids(nodes, prims, root, packet_width, static_ids)
    if records:
        prims = mark_ellipsoid_lanes(nodes, prims, root, packet_width, *records)
    seconds = time.perf_counter() - t0
    if out["max_wide_depth"] > MAX_WIDE_DEPTH:  # cannot happen with max_depth <= 38
        raise RuntimeError(f"BVH too deep for the traversal stack: {out['max_wide_depth']}")
    out["n_triangles"] = len(tris)
    out["n_spheres"] = len(sph)
    out["n_ellipsoids"] = len(ell) if ell is not None else 0
    out["n_moving_spheres"] = len(moving_spheres) if moving_spheres is not None else 0
    out["n_moving_triangles"] = len(moving_triangles) if moving_triangles is not None else 0
    out["motion_steps"] = max((len(x.times) for x in (moving_spheres, moving_triangles) if x is not None and len(x)), default=0)
    out["n_disks"] = len(disks) if disks is not None else 0
    out["n_moving_disks"] = disks.n_moving() if disks is not None else 0
    if disks is not None and disks.n_moving() and disks.times is not None:
        out["motion_steps"] = max(out["motion_steps"], len(disks.times))
    out["n_primitives"] = len(tris) - out["parallelograms"] + len(sph)
    return BVH(nodes=nodes, prims=prims, root=root, packet_width=packet_width, build_seconds=seconds, stats=out)


LEAF_TRI, LEAF_SPH, LEAF_PAR = 0, 1, 2


def decode_leaf(ref: int) -> tuple[int, int, int]:
    """(kind, packets, offset in units of packet_width floats) of a leaf reference."""
    code = ~ref & 0x7FFFFFFF
    return code >> _KIND_SHIFT, ((code >> _PACKETS_SHIFT) & (_MAX_PACKETS - 1)) + 1, 2 * (code & ((1 << _OFFSET_BITS) - 1))


ROW_TRI_V0, ROW_TRI_E1, ROW_TRI_E2, ROW_TRI_ID = (layout.TRIANGLE.row(r) for r in ("v0_x", "e1_x", "e2_x", "id"))
ROW_PAR_P0, ROW_PAR_E1, ROW_PAR_E2 = (layout.PARALLELOGRAM.row(r) for r in ("p0_x", "e1_x", "e2_x"))
ROW_PAR_IDA, ROW_PAR_DK, ROW_PAR_IDB = (layout.PARALLELOGRAM.row(r) for r in ("ida", "dk", "idb"))
ROW_SPH_C, ROW_SPH_RADIUS, ROW_SPH_TOLBASE, ROW_SPH_ID = (layout.SPHERE.row(r) for r in ("c_x", "radius", "tolbase", "id"))


def _put(rows: np.ndarray, first: int, xyz: np.ndarray) -> None:
    """Rows first..first+2 of each packet: x, y, z of (k, 3, 1) values."""
    rows[:, first : first + 3] = xyz


def triangle_packets(triangles: np.ndarray, packet_width: int = PACKET_WIDTH) -> np.ndarray:
    """One leaf packet per triangle (its lanes all repeat it), laid out exactly as the
    builder writes packets: for testing the intersector on single triangles."""
    t = np.ascontiguousarray(triangles, np.float32).reshape(-1, 3, 3)
    rows = np.empty((len(t), TRI_ROWS, packet_width), np.float32)
    _put(rows, ROW_TRI_V0, t[:, 0, :, None])
    _put(rows, ROW_TRI_E1, (t[:, 1] - t[:, 0])[:, :, None])
    _put(rows, ROW_TRI_E2, (t[:, 2] - t[:, 0])[:, :, None])
    rows[:, ROW_TRI_ID] = np.arange(len(t), dtype=np.int32).view(np.float32)[:, None]
    return rows.reshape(-1)


def parallelogram_packets(corners: np.ndarray, ids: np.ndarray | None = None, packet_width: int = PACKET_WIDTH) -> np.ndarray:
    """One leaf packet per parallelogram of ``corners`` (k, 4, 3: p0 p1 p2 p3, p2 = p1 + p3 - p0
    up to rounding), laid out as the builder writes them (triangle ids ``ids`` (k, 2), by
    default 2i and 2i + 1): for testing the intersector on single parallelograms."""
    c = np.ascontiguousarray(corners, np.float32).reshape(-1, 4, 3)
    k = len(c)
    ids = np.stack([2 * np.arange(k), 2 * np.arange(k) + 1], 1) if ids is None else np.asarray(ids).reshape(-1, 2)
    rows = np.empty((k, PAR_ROWS, packet_width), np.float32)
    _put(rows, ROW_PAR_P0, c[:, 0, :, None])
    _put(rows, ROW_PAR_E1, (c[:, 1] - c[:, 0])[:, :, None])
    _put(rows, ROW_PAR_E2, (c[:, 3] - c[:, 0])[:, :, None])
    rows[:, ROW_PAR_IDA] = ids[:, 0].astype(np.int32).view(np.float32)[:, None]
    rows[:, ROW_PAR_DK] = closure_slack(c)[:, None]
    rows[:, ROW_PAR_IDB] = ids[:, 1].astype(np.int32).view(np.float32)[:, None]
    return rows.reshape(-1)


def closure_slack(corners: np.ndarray) -> np.ndarray:
    """2 |p1 + p3 - p0 - p2|_1 per parallelogram (float64 on the float32 corners), rounded up to
    float32 exactly as the builder does."""
    c = np.asarray(corners, np.float32).astype(np.float64).reshape(-1, 4, 3)
    s = 2.0 * np.abs((c[:, 1] + c[:, 3]) - (c[:, 0] + c[:, 2])).sum(axis=1)
    f = s.astype(np.float32)
    return np.where(f.astype(np.float64) < s, np.nextafter(f, np.float32(np.inf)), f).astype(np.float32)


def sphere_packets(spheres: np.ndarray, packet_width: int = PACKET_WIDTH) -> np.ndarray:
    """One leaf packet per sphere (lanes repeat it), laid out as the builder writes them."""
    s = np.ascontiguousarray(spheres, np.float32).reshape(-1, 4)
    r = np.abs(s[:, 3])
    rows = np.empty((len(s), SPH_ROWS, packet_width), np.float32)
    _put(rows, ROW_SPH_C, s[:, :3, None])
    rows[:, ROW_SPH_RADIUS] = r[:, None]
    rows[:, ROW_SPH_TOLBASE] = (r * (r + np.abs(s[:, :3]).max(axis=1)))[:, None]
    rows[:, ROW_SPH_ID] = np.arange(len(s), dtype=np.int32).view(np.float32)[:, None]
    return rows.reshape(-1)
