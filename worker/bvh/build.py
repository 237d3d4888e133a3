"""Build the device BVH of a scene's triangles and spheres.

The work happens in the compiled helper ``worker.bvh._build`` (binned SAH in C,
single-threaded; ~0.6 s for 1M triangles here). It builds a binned-SAH BVH2
over the primitive boxes, collapses it into 8-wide nodes with the optimal SAH
dynamic programme of Ylitie et al. 2017 (a third fewer nodes than greedily
opening the largest child) and writes the two float32 buffers that
``kernels/geometry/bvh_layout.cl`` describes:

* ``nodes``: 64 floats (256 bytes) per wide node: the boxes of its 8 children
  as SoA rows ``lo.x, hi.x, lo.y, hi.y, lo.z, hi.z`` (8 floats each), then 8
  child references (int32 bits), then 8 floats of padding;
* ``prims``: leaf packets of ``packet_width`` primitives in SoA rows; a
  triangle packet has 10 rows (v0 xyz, e1 xyz, e2 xyz, id), a
  sphere packet 6 rows (centre xyz, radius, tolerance base, id).

Child references: ``>= 0`` inner node index; ``EMPTY_REF`` (INT32_MIN) no
child; other negatives ``~code`` are leaves, ``code = kind << 30 |
(packets - 1) << 27 | offset`` with ``offset`` counted in units of
``packet_width`` floats and ``kind`` 0 for triangles, 1 for spheres. Triangles
and spheres get separate trees; when both exist node 0 is a root whose two
children are their roots.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import _build

WIDE = _build.WIDE
NODE_FLOATS = _build.NODE_FLOATS
TRI_ROWS = _build.TRI_ROWS
SPH_ROWS = _build.SPH_ROWS
EMPTY_REF = _build.EMPTY_REF

# Defaults chosen by bench/rays.py measurements (see the module docstring there).
PACKET_WIDTH = 8
MAX_LEAF = 8
BINS = 16
PACKET_COST = 1.0  # SAH cost of a leaf packet relative to a node test
# BVH2 depth cap (median splits take over near it). The kernels' traversal stack
# (64 entries) is overflow-proof for wide trees up to 40 levels deep.
MAX_DEPTH = 38
MAX_WIDE_DEPTH = 40


@dataclass
class BVH:
    nodes: np.ndarray          # float32, NODE_FLOATS per wide node
    prims: np.ndarray          # float32 leaf packets
    root: int                  # child reference of the root (EMPTY_REF: nothing)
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


def build_bvh(
    triangles: np.ndarray,
    spheres: np.ndarray | None = None,
    *,
    packet_width: int = PACKET_WIDTH,
    max_leaf: int = MAX_LEAF,
    bins: int = BINS,
    max_depth: int = MAX_DEPTH,
    packet_cost: float = PACKET_COST,
) -> BVH:
    """The device BVH of ``triangles`` (n, 3, 3) and ``spheres`` (m, 4: centre, radius)."""
    tris = _as_f32(triangles, (3, 3), "triangles")
    sph = _as_f32(spheres if spheres is not None else np.zeros((0, 4), np.float32), (4,), "spheres")
    if not 4 <= max_depth <= MAX_DEPTH:
        raise ValueError(f"max_depth must be in 4..{MAX_DEPTH}")
    t0 = time.perf_counter()
    out = _build.build(tris, sph, packet_width, max_leaf, bins, max_depth, packet_cost)
    seconds = time.perf_counter() - t0
    nodes = np.frombuffer(out.pop("nodes"), dtype=np.float32)
    prims = np.frombuffer(out.pop("prims"), dtype=np.float32)
    root = int(out.pop("root"))
    if out["max_wide_depth"] > MAX_WIDE_DEPTH:  # cannot happen with max_depth <= 38
        raise RuntimeError(f"BVH too deep for the traversal stack: {out['max_wide_depth']}")
    out["n_triangles"] = len(tris)
    out["n_spheres"] = len(sph)
    return BVH(nodes=nodes, prims=prims, root=root, packet_width=packet_width, build_seconds=seconds, stats=out)


def decode_leaf(ref: int) -> tuple[int, int, int]:
    """(kind, packets, offset in units of packet_width floats) of a leaf reference."""
    code = ~ref & 0x7FFFFFFF
    return code >> 30, ((code >> 27) & 7) + 1, code & ((1 << 27) - 1)


def triangle_packets(triangles: np.ndarray, packet_width: int = PACKET_WIDTH) -> np.ndarray:
    """One leaf packet per triangle (its lanes all repeat it), laid out exactly as the
    builder writes packets: for testing the intersector on single triangles."""
    t = np.ascontiguousarray(triangles, np.float32).reshape(-1, 3, 3)
    rows = np.empty((len(t), TRI_ROWS, packet_width), np.float32)
    rows[:, 0:3] = t[:, 0, :, None]
    rows[:, 3:6] = (t[:, 1] - t[:, 0])[:, :, None]
    rows[:, 6:9] = (t[:, 2] - t[:, 0])[:, :, None]
    rows[:, 9] = np.arange(len(t), dtype=np.int32).view(np.float32)[:, None]
    return rows.reshape(-1)


def sphere_packets(spheres: np.ndarray, packet_width: int = PACKET_WIDTH) -> np.ndarray:
    """One leaf packet per sphere (lanes repeat it), laid out as the builder writes them."""
    s = np.ascontiguousarray(spheres, np.float32).reshape(-1, 4)
    r = np.abs(s[:, 3])
    rows = np.empty((len(s), SPH_ROWS, packet_width), np.float32)
    rows[:, 0:3] = s[:, :3, None]
    rows[:, 3] = r[:, None]
    rows[:, 4] = (r * (r + np.abs(s[:, :3]).max(axis=1)))[:, None]
    rows[:, 5] = np.arange(len(s), dtype=np.int32).view(np.float32)[:, None]
    return rows.reshape(-1)
