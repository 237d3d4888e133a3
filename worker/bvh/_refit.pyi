"""Types of the compiled refit (and alias loop) in _refit.c (mypy cannot read a C extension)."""

from typing import Any

import numpy as np

def refit(
    nodes: np.ndarray,
    prims: np.ndarray,
    root: int,
    packet_width: int,
    triangles: np.ndarray,
    spheres: np.ndarray,
    nodes_out: np.ndarray,
    prims_out: np.ndarray,
    sphere_boxes: np.ndarray | None = None,
) -> dict[str, Any]:
    """``sphere_boxes``: the builder's boxes of the sphere tree's primitives (record lanes take theirs).
    ``prim_spans`` and ``node_spans`` (bytes of int64 [start, end) float pairs) and the refit's counters (int)."""

def sah_cost(nodes: np.ndarray, root: int, packet_width: int, packet_cost: float = 1.0) -> float:
    """The tree's SAH cost relative to its root box (node test 1, leaf packet ``packet_cost``)."""

def check_leaves(leaves: np.ndarray, prims: np.ndarray, packet_width: int, triangles: np.ndarray, spheres: np.ndarray) -> None:
    """A fetched tree's leaves (int32 references as float32 bits) against the geometry; ValueError "prepared BVH: ..." if off."""

def check_tree(nodes: np.ndarray, root: int, max_depth: int) -> bytes:
    """A fetched tree's inner nodes (references in range, a tree, at most ``max_depth`` levels, finite boxes): its
    reachable leaf references as int32 bytes; ValueError "prepared BVH: ..." if off."""

def alias_fill(scaled: np.ndarray, keep: np.ndarray, alias: np.ndarray) -> None:
    """Vose's loop (worker/scene_compile.py alias_table's, step for step): ``scaled`` float64 (consumed), ``keep``
    float64 and ``alias`` int32 of its length, set where the loop sets them; TypeError for other buffers."""
