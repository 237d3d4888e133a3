"""Prepared BVHs (worker/bvh/prepared.py): a blob round-trips bit for bit, and a corrupt or
hostile one is refused before any kernel sees it."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from worker.bvh import prepared
from worker.bvh.build import EMPTY_REF, NODE_FLOATS, build_bvh
from worker.geometry import find_parallelograms


def _scene(seed: int = 3):
    rng = np.random.default_rng(seed)
    tris = (rng.random((3000, 1, 3)) * 8 + rng.normal(0, 0.05, (3000, 3, 3))).astype(np.float32)
    # a few parallelograms: unit squares split into (p0, p1, p2), (p0, p2, p3)
    p0 = rng.random((40, 3)).astype(np.float32) * 8
    e1, e2 = np.float32([0.5, 0, 0]), np.float32([0, 0.5, 0])
    quads = np.stack([np.stack([p0, p0 + e1, p0 + e1 + e2], 1), np.stack([p0, p0 + e1 + e2, p0 + e2], 1)], 1).reshape(-1, 3, 3)
    tris = np.concatenate([tris, quads.astype(np.float32)])
    sph = np.concatenate([rng.random((200, 3)) * 8, rng.random((200, 1)) * 0.2 + 0.01], 1).astype(np.float32)
    pairs = find_parallelograms(tris)
    return tris, sph, pairs


@pytest.fixture(scope="module")
def built():
    tris, sph, pairs = _scene()
    bvh = build_bvh(tris, sph, pairs=pairs)
    return tris, sph, pairs, bvh


def test_a_prepared_bvh_round_trips_bit_for_bit(built):
    tris, sph, pairs, bvh = built
    assert len(pairs) == 40
    back = prepared.from_bytes(prepared.to_bytes(bvh), tris, sph)
    assert back.root == bvh.root and back.packet_width == bvh.packet_width
    assert np.array_equal(back.nodes.view(np.uint32), bvh.nodes.view(np.uint32))
    assert np.array_equal(back.prims.view(np.uint32), bvh.prims.view(np.uint32))
    assert back.stats["packets"] == bvh.stats["packets"]


def test_the_key_changes_with_any_input_and_only_then(built):
    tris, sph, pairs, _ = built
    key = prepared.geometry_key(tris, sph, pairs)
    assert key == prepared.geometry_key(tris.copy(), sph.copy(), pairs.copy())
    moved = tris.copy()
    moved[17, 1, 2] = np.nextafter(moved[17, 1, 2], np.float32(np.inf))
    assert prepared.geometry_key(moved, sph, pairs) != key
    assert prepared.geometry_key(tris, sph[:-1], pairs) != key
    assert prepared.geometry_key(tris, sph, pairs[:-1]) != key
    assert prepared.geometry_key(tris, sph, pairs, {"max_leaf": 4}) != key
    none = np.zeros((0, 4), np.float32), np.zeros((0, 2), np.int32)
    assert prepared.geometry_key(tris, *none) not in (key, prepared.geometry_key(tris[:-1], *none))


def _parts(blob: bytes):
    n_head = struct.unpack_from("<I", blob, len(prepared.MAGIC))[0]
    start = len(prepared.MAGIC) + 4
    header = json.loads(blob[start : start + n_head])
    body = np.frombuffer(blob, np.float32, offset=start + n_head).copy()
    return header, body[: header["nodes"]], body[header["nodes"] :]


def _blob(header: dict, nodes: np.ndarray, prims: np.ndarray) -> bytes:
    head = json.dumps(header).encode()
    return prepared.MAGIC + struct.pack("<I", len(head)) + head + nodes.astype("<f4").tobytes() + prims.astype("<f4").tobytes()


def _children(nodes: np.ndarray) -> np.ndarray:
    return nodes.reshape(-1, NODE_FLOATS)[:, 48:56].view(np.int32)


def _corruptions(header, nodes, prims, tris):
    """(what, header, nodes, prims) variants of a good blob, each of which must be refused."""
    n_nodes = len(nodes) // NODE_FLOATS
    kids = _children(nodes)
    inner = np.argwhere(kids >= 0)
    leaf = np.argwhere((kids < 0) & (kids != EMPTY_REF))
    r, c = inner[-1]

    def with_child(value, at=(r, c)):
        n = nodes.copy()
        _children(n)[at] = value
        return n

    yield "child out of range", header, with_child(n_nodes), prims
    for what, value, at in (("NaN", np.nan, 3), ("inf", np.inf, 8 + 5), ("-inf", -np.inf, 40 + 7)):
        n = nodes.copy()  # a box value of a node the root reaches (the root's own): lo x lane 3, hi x lane 5, hi z lane 7
        n[header["root"] * NODE_FLOATS + at] = value
        yield f"a {what} box", header, n, prims
    yield "cycle to the root", header, with_child(header["root"]), prims
    yield "a node with two parents", header, with_child(int(kids[r, c]), at=tuple(inner[0])), prims
    lr, lc = leaf[0]
    code = ~int(kids[lr, lc]) & 0x7FFFFFFF
    yield "unknown leaf kind", header, with_child(~((3 << 29) | (code & ((1 << 29) - 1)))), prims
    yield "leaf past the primitives", header, with_child(~((code >> 26 << 26) | ((len(prims) // 8) // 2))), prims
    bad_id = prims.copy().reshape(-1, 8)
    bad_id[9:10] = np.full((1, 8), len(tris) + 5, np.int32).view(np.float32)  # the first packet's id row
    yield "primitive id out of range", header, nodes, bad_id.reshape(-1)
    moved = prims.copy()
    moved[0] += 1.0
    yield "a vertex that is not this geometry's", header, nodes, moved
    yield "truncated", header, nodes, prims[:-16]
    yield "other builder", {**header, "builder": "0" * 16}, nodes, prims
    yield "bad packet width", {**header, "packet_width": 5}, nodes, prims
    yield "bad root", {**header, "root": n_nodes + 3}, nodes, prims
    # counts no int holds, or no int32 (JSON's 1e400 reads as inf): refused as the others, not an OverflowError
    for field in ("root", "packet_width", "nodes", "prims"):
        yield f"{field} inf", {**header, field: float("inf")}, nodes, prims
    yield "root below int32", {**header, "root": -(2**70)}, nodes, prims


def test_corrupt_or_hostile_blobs_are_refused(built):
    tris, sph, pairs, bvh = built
    header, nodes, prims = _parts(prepared.to_bytes(bvh))
    assert prepared.from_bytes(_blob(header, nodes, prims), tris, sph).root == bvh.root  # the harness itself is sound
    for what, h, n, p in _corruptions(header, nodes, prims, tris):
        with pytest.raises(ValueError, match="prepared BVH"):
            prepared.from_bytes(_blob(h, n, p), tris, sph)
            pytest.fail(f"accepted: {what}")
    for junk in (b"", b"clfarm-bvh\n", b"clfarm-bvh\n\xff\xff\xff\xff{}", b"clfarm-bvh\n\x02\x00\x00\x00{]", b"GIF89a" * 10):
        with pytest.raises(ValueError):
            prepared.from_bytes(junk, tris, sph)
    # another geometry with the same counts: the vertex check catches it
    other_tris, other_sph, _ = _scene(seed=4)
    with pytest.raises(ValueError, match="not this geometry"):
        prepared.from_bytes(prepared.to_bytes(bvh), other_tris[: len(tris)], sph)


def test_a_deep_chain_is_refused():
    """A hand-made chain of nodes deeper than the traversal stack (each node's one child the next)."""
    tris, sph, _ = _scene()
    depth = 45
    nodes = np.zeros((depth, NODE_FLOATS), np.float32)
    kids = nodes[:, 48:56].view(np.int32)
    kids[:] = EMPTY_REF
    kids[:-1, 0] = np.arange(1, depth)
    header = {"format": prepared.FORMAT, "builder": prepared.BUILDER_VERSION, "root": 0, "packet_width": 8, "nodes": nodes.size, "prims": 0}
    with pytest.raises(ValueError, match="deeper"):
        prepared.from_bytes(_blob(header, nodes.reshape(-1), np.zeros(0, np.float32)), tris, sph)


def _kind_packets(bvh, kind: int) -> list[int]:
    """The first prims float of every packet of leaves of ``kind`` (0 triangles, 1 spheres, 2 parallelograms)."""
    from worker.bvh.build import decode_leaf

    leaves = prepared._tree_leaves(bvh.nodes, bvh.root)
    rows = {0: prepared.TRI_ROWS, 1: prepared.SPH_ROWS, 2: prepared.PAR_ROWS}[kind]
    out = []
    for ref in leaves:
        k, packets, first = decode_leaf(int(ref))
        if k == kind:
            out += [(first + p * rows) * bvh.packet_width for p in range(packets)]
    return out


def _verdict(check, blob: bytes, tris, sph) -> str:
    try:
        check(blob, tris, sph)
    except ValueError as e:
        return str(e)
    return "accepted"


@pytest.mark.skipif(prepared._compiled_check is None or prepared._compiled_tree is None, reason="worker/bvh/_refit.c is not built")
def test_the_compiled_leaf_check_gives_the_numpy_checks_verdicts(built, monkeypatch):
    """_refit.c's check_tree and check_leaves against prepared.py's numpy checks: the same verdict
    and message for the good blob, every corruption above, and a flipped bit in each row a lane of each kind
    (triangle, sphere, parallelogram) is checked by."""
    tris, sph, pairs, bvh = built
    header, nodes, prims = _parts(prepared.to_bytes(bvh))
    blobs = [("good", _blob(header, nodes, prims))]
    blobs += [(what, _blob(h, n, p)) for what, h, n, p in _corruptions(header, nodes, prims, tris)]
    w = bvh.packet_width
    checked_rows = {
        0: (prepared.ROW_TRI_V0, prepared.ROW_TRI_E1 + 1, prepared.ROW_TRI_E2 + 2, prepared.ROW_TRI_ID),
        1: (prepared.ROW_SPH_C + 1, prepared.ROW_SPH_RADIUS, prepared.ROW_SPH_ID),
        2: (prepared.ROW_PAR_P0 + 2, prepared.ROW_PAR_E1, prepared.ROW_PAR_E2 + 1, prepared.ROW_PAR_IDA, prepared.ROW_PAR_IDB),
    }
    for kind, rows in checked_rows.items():
        first = _kind_packets(bvh, kind)
        assert first, f"the scene has no leaf of kind {kind}"
        for row in rows:
            for lane, bit in ((0, 0), (w - 1, 31), (3, 22)):
                p = prims.copy()
                p[first[len(first) // 2] + row * w + lane : None][:1].view(np.uint32)[:] ^= np.uint32(1 << bit)
                blobs.append((f"kind {kind} row {row} lane {lane} bit {bit}", _blob(header, nodes, p)))
    compiled = [_verdict(prepared.from_bytes, b, tris, sph) for _, b in blobs]
    monkeypatch.setattr(prepared, "_compiled_check", None)
    monkeypatch.setattr(prepared, "_compiled_tree", None)
    numpy_check = [_verdict(prepared.from_bytes, b, tris, sph) for _, b in blobs]
    for (what, _), c, n in zip(blobs, compiled, numpy_check, strict=True):
        assert c == n, f"{what}: compiled {c!r}, numpy {n!r}"
    assert compiled[0] == "accepted" and compiled.count("accepted") == 1


@pytest.mark.skipif(prepared._compiled_check is None, reason="worker/bvh/_refit.c is not built")
def test_the_leaf_check_on_two_threads_refuses_a_bad_lane_in_either_half(built, monkeypatch):
    """The compiled leaf check split into halves (as past _TWO_THREAD_LEAVES leaves on a big
    scene): the good blob accepted, a bad lane in the first half's or the second half's leaves refused."""
    tris, sph, pairs, bvh = built
    monkeypatch.setattr(prepared, "_TWO_THREAD_LEAVES", 2)
    header, nodes, prims = _parts(prepared.to_bytes(bvh))
    assert prepared.from_bytes(_blob(header, nodes, prims), tris, sph).root == bvh.root
    first = _kind_packets(bvh, 0)
    for packet in (min(first), max(first)):  # (the check takes the leaves in prims order: one in each half)
        p = prims.copy()
        p[packet + prepared.ROW_TRI_ID * bvh.packet_width] = np.array([len(tris) + 1], np.int32).view(np.float32)[0]
        with pytest.raises(ValueError, match="primitive id is out of range"):
            prepared.from_bytes(_blob(header, nodes, p), tris, sph)


@pytest.mark.skipif(prepared._compiled_tree is None, reason="worker/bvh/_refit.c is not built")
def test_the_compiled_tree_check_refuses_hostile_nodes_itself(built):
    """_refit.c's check_tree called directly (what from_bytes hands it is already sized, so these
    reach it only here): a short nodes buffer, a root past the nodes, a child out of range, a NaN box."""
    _, _, _, bvh = built
    nodes = bvh.nodes.copy()
    leaves = np.frombuffer(prepared._compiled_tree(nodes, bvh.root, prepared.MAX_WIDE_DEPTH), np.int32)
    assert np.array_equal(np.sort(leaves), np.sort(prepared._numpy_tree_leaves(nodes, bvh.root)))
    with pytest.raises(ValueError, match="bad array sizes"):
        prepared._compiled_tree(nodes[:-1], bvh.root, prepared.MAX_WIDE_DEPTH)
    with pytest.raises(ValueError, match="root out of range"):
        prepared._compiled_tree(nodes, len(nodes) // NODE_FLOATS, prepared.MAX_WIDE_DEPTH)
    bad = nodes.copy()
    _children(bad)[bvh.root, 0] = len(nodes) // NODE_FLOATS + 7
    with pytest.raises(ValueError, match="child reference is out of range"):
        prepared._compiled_tree(bad, bvh.root, prepared.MAX_WIDE_DEPTH)
    bad = nodes.copy()
    bad[bvh.root * NODE_FLOATS + 17] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        prepared._compiled_tree(bad, bvh.root, prepared.MAX_WIDE_DEPTH)
