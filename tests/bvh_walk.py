"""A walk over the 8-wide BVH's nodes for tests that check the tree against its primitives by
brute force (kernels/layout/bvh.py: a node's 48 box floats, min x/max x/min y/... for its 8
children, then its 8 child references; a reference >= 0 is a node, < 0 a leaf)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from worker.bvh.build import EMPTY_REF, NODE_FLOATS


def child_box(nodes: np.ndarray, i: int, c: int) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of node i's child slot c."""
    return nodes[i, [c, 16 + c, 32 + c]], nodes[i, [8 + c, 24 + c, 40 + c]]


def walk_tree(bvh, leaf: Callable, inner: Callable | None = None) -> None:
    """leaf(ref, lo, hi) for every leaf reference with the box its parent holds for it (a tree
    that is one leaf: lo, hi None); inner(ref, lo, hi) for every inner child node likewise."""
    nodes = bvh.nodes.reshape(-1, NODE_FLOATS)
    children = nodes[:, 48:56].view(np.int32)
    stack = [int(bvh.root)] if bvh.root >= 0 else []
    if bvh.root < 0 and bvh.root != EMPTY_REF:
        leaf(int(bvh.root), None, None)
    while stack:  # (a stack, not recursion: deep trees)
        i = stack.pop()
        for c in range(8):
            ref = int(children[i, c])
            if ref == EMPTY_REF:
                continue
            lo, hi = child_box(nodes, i, c)
            if ref >= 0:
                if inner is not None:
                    inner(ref, lo, hi)
                stack.append(ref)
            else:
                leaf(ref, lo, hi)
