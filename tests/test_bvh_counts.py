"""What a ray's walk does, and the tree shape that keeps it short: the -DBVH_COUNT build of
the walks (kernels/geometry/trace_counts.cl, bench/rays.py --count) against the walks' own
bookkeeping, and the builder's split by kind (worker/bvh/_build.c) that puts a room's walls
beside the mesh at the root instead of inside room-sized nodes with parts of it."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_kernels import device

from bench.rays import traversal_counts
from tests.test_intersect_parallelogram import room_with_random_mesh
from worker.bvh.build import EMPTY_REF, LEAF_PAR, NODE_FLOATS, decode_leaf
from worker.geometry import GeometryBuffers, RayQueries

CHILD = 48  # kernels/layout/bvh.py: the child references' row of a wide node


@pytest.fixture(scope="module")
def dev():
    return device()


@pytest.fixture(scope="module")
def room_with_mesh():
    """The Cornell box's six rectangles (walls, ceiling, light; its boxes removed) around 3000
    small random triangles in its middle: the bench scenes' shape, small."""
    room, tris = room_with_random_mesh(np.random.default_rng(5))
    assert len(room.parallelograms) == 6
    return tris, GeometryBuffers.build(tris, None, parallelograms=room.parallelograms)


def _root_children(bvh) -> np.ndarray:
    node = bvh.nodes.reshape(-1, NODE_FLOATS)[bvh.root]
    refs = node[CHILD : CHILD + 8].view(np.int32)
    return refs[refs != EMPTY_REF]


def test_the_walls_are_children_of_the_root(room_with_mesh):
    """Every wall is a leaf of its own right under the root, the mesh in the other slots:
    no centroid bin separates walls at the room's sides from a mesh in its middle, so
    without the split by kind the top nodes held walls and mesh parts together and every
    ray entered their room-sized boxes."""
    _, geo = room_with_mesh
    assert geo.bvh.stats["kind_splits"] >= 1
    kids = _root_children(geo.bvh)
    walls = [int(r) for r in kids if r < 0 and decode_leaf(int(r))[0] == LEAF_PAR]
    assert len(walls) == 6
    assert all(decode_leaf(w)[1] == 1 for w in walls)  # one packet: one wall each
    assert any(r >= 0 for r in kids)  # the mesh: a node beside them


def test_counts_follow_the_walks(dev, room_with_mesh):
    """The counters against what each walk must do: a ray that misses the root box tests one
    node and nothing else; an any-hit ray that is not occluded visits every child it enters
    (nodes + leaves = 1 + entered); a closest-hit ray visits at most those (the rest are
    culled behind its hit) and tests a leaf for every hit; a leaf has at least one packet."""
    tris, geo = room_with_mesh
    q = RayQueries(dev, geo)
    rng = np.random.default_rng(9)
    n = 3000
    o = rng.uniform(-0.9, 0.9, (n, 3)).astype(np.float32)
    d = rng.normal(size=(n, 3)).astype(np.float32)
    o[:50] = (5.0, 5.0, 5.0)  # outside the room, pointing away from it
    d[:50] = (1.0, 0.0, 0.0)
    rays = q.upload_rays(o, d, 3.0e38)
    closest = traversal_counts(q, rays, "closest")
    assert (closest[:50] == (1, 0, 0, 0)).all()
    _, _, _, prim = q.closest(o, d)
    hit = prim >= 0
    assert hit[50:].mean() > 0.5
    nodes, entered, leaves, packets = closest.T
    assert (leaves[hit] >= 1).all() and (packets >= leaves).all()
    assert (nodes + leaves <= 1 + entered).all()
    assert (nodes[50:] >= 2).any()  # the mesh's nodes are walked into, not only the root

    short = q.upload_rays(o, d * np.float32(0.05), 1.0)  # short segments: most end in the open
    occluded = q.occluded(o, d * np.float32(0.05), 1.0)
    counts = traversal_counts(q, short, "occluded")
    free = ~np.asarray(occluded, bool)
    assert free.mean() > 0.3
    nodes, entered, leaves, packets = counts[free].T
    np.testing.assert_array_equal(nodes + leaves, 1 + entered)
    assert (packets == leaves).all()  # one packet per leaf here, each tested: nothing was hit
