"""Prepared BVHs: a built BVH as bytes that other workers fetch instead of building it again.

The first worker to prepare a job's geometry stores its BVH with the API
(``PUT /v1/prepared/{key}``); every other worker, and every later job with the
same geometry (a new camera, other materials, the next frame of a camera
animation), fetches it. The key is a hash of exactly what the builder reads:
the world-space triangles, spheres and parallelogram pairs, the build options
and `BUILDER_VERSION`. So a blob can only ever be used for the geometry it was
built from.

A blob comes over the network from another machine: it is untrusted input.
`from_bytes` checks it completely before anything reaches a kernel, so that a
corrupt or hostile blob is refused (ValueError, and the worker builds the BVH
itself) and never reads outside a buffer or loops in the traversal:

* the header, array sizes and the packet width;
* every child reference: inner nodes in range, each node the child of at most
  one node and the root of none (so the nodes reachable from the root form a
  tree: no cycles), no deeper than the traversal stack allows;
* every leaf: a known kind, its packets inside ``prims``;
* every primitive id of every lane in range, and the vertex rows of every
  triangle and parallelogram packet and the centre and radius rows of every
  sphere packet equal to this worker's own geometry, bit for bit.

* every box value of every reachable node finite (no NaN or inf; an empty slot's too).

What is not checked is whether the node boxes bound their children: a wrong
(finite) box makes rays miss (a wrong image), not a fault. The format: the magic line,
the header's length, a JSON header padded with spaces so that the arrays start
at an `ALIGN`-byte offset, then the ``nodes`` and ``prims`` float32 arrays.

Memory (a 1.3M-triangle scene's blob is 62 MB, a quarter of its device
buffers): `from_bytes` copies nothing. Its arrays are views of the blob, so
that a blob read into an aligned buffer (worker/zero_copy.py: `read_aligned`,
and the API client's `prepared`) becomes the device's BVH where it lies; the
checks go through the leaves `_CHECK_LEAVES` at a time, so their
temporaries stay a few MB whatever the scene. `to_parts` is the blob as its
three pieces, for a writer that needs no joined copy.
"""

from __future__ import annotations

import hashlib
import json
import struct
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..zero_copy import ALIGN
from .build import (
    _KIND_SHIFT,
    _MAX_PACKETS,
    _OFFSET_BITS,
    _PACKETS_SHIFT,
    BVH,
    EMPTY_REF,
    MAX_WIDE_DEPTH,
    NODE_FLOATS,
    PAR_ROWS,
    ROW_PAR_E1,
    ROW_PAR_E2,
    ROW_PAR_IDA,
    ROW_PAR_IDB,
    ROW_PAR_P0,
    ROW_SPH_C,
    ROW_SPH_ID,
    ROW_SPH_RADIUS,
    ROW_TRI_E1,
    ROW_TRI_E2,
    ROW_TRI_ID,
    ROW_TRI_V0,
    SPH_ROWS,
    TRI_ROWS,
    WIDE,
)

try:  # the compiled leaf check (worker/bvh/_refit.c); the numpy one below without it
    from ._refit import check_leaves as _compiled_check
except ImportError:  # (not built, or an extension built before it had check_leaves)
    _compiled_check = None  # type: ignore[assignment]
try:  # the compiled tree check (worker/bvh/_refit.c); the numpy walk below without it
    from ._refit import check_tree as _compiled_tree
except ImportError:  # (not built, or an extension built before it had check_tree)
    _compiled_tree = None  # type: ignore[assignment]

MAGIC = b"clfarm-bvh\n"
FORMAT = 1
# geometry_key's own form: 2 hashes each array's bytes as two halves (on two threads). A new form makes
# new keys, so that the blobs stored under the old ones are simply not found (and age out of the LRU).
KEY_FORMAT = 2
_KEY_SPLIT_BYTES = 1 << 20
# The builder's sources: a change to any of them makes a new key (and old blobs unused).
_SOURCES = ("_build.c", "bvh_layout.h", "build.py")
_HEADER_MAX = 64 * 1024
_LEAF_ROWS = {0: TRI_ROWS, 1: SPH_ROWS, 2: PAR_ROWS}
_STAT_KEYS_MAX = 64
# Leaves checked at once: at most 8 packets each, 8192 triangle packets of 8 lanes gather 2.4 MB of vertices.
_CHECK_LEAVES = 1024
# Leaves past which the compiled check runs as two halves on two threads (a thread start is ~0.1 ms).
_TWO_THREAD_LEAVES = 4096


def _builder_version() -> str:
    h = hashlib.sha256(f"format {FORMAT}".encode())
    here = Path(__file__).parent
    for name in _SOURCES:
        h.update(name.encode() + b"\0" + (here / name).read_bytes())
    return h.hexdigest()[:16]


BUILDER_VERSION = _builder_version()


def geometry_key(triangles: np.ndarray, spheres: np.ndarray, pairs: np.ndarray, options: dict | None = None) -> str:
    """The key of a BVH: a sha256 of the builder's inputs (the float32 / int32 bytes), its options,
    BUILDER_VERSION and KEY_FORMAT. Each array's bytes count by the sha256 digests of their two
    halves (`_half_digests`), so that a big array is hashed on two threads at once."""
    h = hashlib.sha256(f"key {KEY_FORMAT}\n{BUILDER_VERSION}\n{json.dumps(options or {}, sort_keys=True)}\n".encode())
    for name, a, dtype in (("triangles", triangles, np.float32), ("spheres", spheres, np.float32), ("pairs", pairs, np.int32)):
        arr = np.ascontiguousarray(a, dtype)
        h.update(f"{name} {arr.shape}\n".encode())
        for digest in _half_digests(arr.reshape(-1).view(np.uint8).data):  # (bytes: 1-D uint8, empty too)
            h.update(digest)
    return h.hexdigest()


def _half_digests(data: memoryview) -> tuple[bytes, bytes]:
    """The sha256 digests of ``data[:n // 2]`` and ``data[n // 2:]`` (bytes): at once on two threads
    past `_KEY_SPLIT_BYTES` (hashlib lets the GIL go while it hashes: a 1.3M-triangle scene's 47 MB
    take ~0.035 s on one core here), one after the other below it."""
    mid = len(data) // 2
    head, tail = data[:mid], data[mid:]
    if len(data) < _KEY_SPLIT_BYTES:
        return _sha256(head), _sha256(tail)
    first: list[bytes] = []
    helper = threading.Thread(target=lambda: first.append(_sha256(head)), name="clfarm-key-half", daemon=True)
    helper.start()
    second = _sha256(tail)
    helper.join()
    return first[0], second


def _sha256(data: memoryview) -> bytes:
    """The digest, by ``update``: it lets the GIL go while it hashes a large buffer, where Python
    3.11's ``hashlib.sha256(data)`` holds it (measured: two threads' halves took as long as one pass)."""
    h = hashlib.sha256()
    h.update(data)
    return h.digest()


def to_parts(bvh: BVH) -> list[bytes | memoryview]:
    """The blob's pieces (magic and header, nodes, prims): the arrays' own memory, not copies."""
    header = {
        "format": FORMAT,
        "builder": BUILDER_VERSION,
        "root": int(bvh.root),
        "packet_width": int(bvh.packet_width),
        "nodes": int(bvh.nodes.size),
        "prims": int(bvh.prims.size),
        "stats": {k: v for k, v in bvh.stats.items() if isinstance(v, (int, float))},
    }
    head = json.dumps(header, separators=(",", ":")).encode()
    head += b" " * (-(len(MAGIC) + 4 + len(head)) % ALIGN)  # the arrays at an ALIGN offset (JSON allows the spaces)
    nodes = np.ascontiguousarray(bvh.nodes, "<f4")
    prims = np.ascontiguousarray(bvh.prims, "<f4")
    return [MAGIC + struct.pack("<I", len(head)) + head, *(a.data.cast("B") if a.size else b"" for a in (nodes, prims))]


def to_bytes(bvh: BVH) -> bytes:
    """The blob: `to_parts` joined (one copy of the arrays)."""
    return b"".join(to_parts(bvh))


def from_bytes(data: bytes | memoryview, triangles: np.ndarray, spheres: np.ndarray) -> BVH:
    """The BVH in ``data`` (any buffer), checked against this worker's geometry (module docstring);
    ValueError when anything is off. Its arrays are views of ``data`` (read-only where it is),
    which they keep alive: aligned when ``data`` is and its header is padded (`to_parts`)."""
    view = memoryview(data)
    if view.nbytes < len(MAGIC) + 4:
        raise ValueError("not a prepared BVH")
    view = view.cast("B")  # (bytes whatever the buffer's format)
    if bytes(view[: len(MAGIC)]) != MAGIC:
        raise ValueError("not a prepared BVH")
    (n_head,) = struct.unpack_from("<I", view, len(MAGIC))
    start = len(MAGIC) + 4
    if n_head > _HEADER_MAX or start + n_head > len(view):
        raise ValueError("prepared BVH: bad header length")
    try:
        header = json.loads(bytes(view[start : start + n_head]))
        root, width = int(header["root"]), int(header["packet_width"])
        n_nodes, n_prims = int(header["nodes"]), int(header["prims"])
        stats = header.get("stats") or {}
    except (ValueError, KeyError, TypeError, OverflowError) as e:  # (OverflowError: a count of inf, int() of 1e400)
        raise ValueError(f"prepared BVH: bad header ({e})") from None
    if not -(2**31) <= root < 2**31:  # a reference is an int32 (a leaf's is negative)
        raise ValueError("prepared BVH: root out of range")
    if header.get("format") != FORMAT or header.get("builder") != BUILDER_VERSION:
        raise ValueError("prepared BVH: another format or builder version")
    if width not in (4, 8, 16) or n_nodes < 0 or n_prims < 0 or n_nodes % NODE_FLOATS or n_prims % (2 * width):
        raise ValueError("prepared BVH: bad array sizes")
    if not isinstance(stats, dict) or len(stats) > _STAT_KEYS_MAX or not all(isinstance(v, (int, float)) for v in stats.values()):
        raise ValueError("prepared BVH: bad statistics")
    body = start + n_head
    if len(view) != body + 4 * (n_nodes + n_prims):
        raise ValueError("prepared BVH: truncated or oversized")
    # views, not copies (astype copies only on a big-endian host, where "<f4" is not float32)
    nodes = np.frombuffer(view, "<f4", n_nodes, body).astype(np.float32, copy=False)
    prims = np.frombuffer(view, "<f4", n_prims, body + 4 * n_nodes).astype(np.float32, copy=False)
    tris = np.ascontiguousarray(triangles, np.float32).reshape(-1, 3, 3)
    sph = np.ascontiguousarray(spheres, np.float32).reshape(-1, 4)
    leaves = _tree_leaves(nodes, root)
    _check_leaves(leaves, prims.reshape(-1, width), tris, sph)
    return BVH(nodes=nodes, prims=prims, root=root, packet_width=width, build_seconds=0.0, stats=dict(stats))


def _tree_leaves(nodes: np.ndarray, root: int) -> np.ndarray:
    """The leaf references reachable from ``root``, after checking that the reachable inner
    nodes form a tree no deeper than the traversal stack allows and that their boxes are
    finite. In C where the refit extension is built (worker/bvh/_refit.c
    check_tree: one pass without the GIL, ~1 ms on the 1.3M-triangle statue against ~8 ms for
    the numpy walk below); the same checks, the same messages."""
    if _compiled_tree is not None:
        return np.frombuffer(_compiled_tree(nodes, root, MAX_WIDE_DEPTH), np.int32)
    return _numpy_tree_leaves(nodes, root)


def _numpy_tree_leaves(nodes: np.ndarray, root: int) -> np.ndarray:
    """`_tree_leaves` with numpy, a level of the tree at a time."""
    n = nodes.size // NODE_FLOATS
    child_col = 6 * WIDE  # the child references follow the six box rows
    children = nodes.reshape(n, NODE_FLOATS)[:, child_col : child_col + WIDE].view(np.int32)
    if root == EMPTY_REF:
        return np.zeros(0, np.int32)
    if root < 0:
        return np.array([root], np.int32)
    if root >= n:
        raise ValueError("prepared BVH: root out of range")
    inner = children[children >= 0]
    if inner.size and inner.max() >= n:
        raise ValueError("prepared BVH: a child reference is out of range")
    parents = np.bincount(inner, minlength=n)
    if parents.max(initial=0) > 1 or parents[root]:
        raise ValueError("prepared BVH: the nodes do not form a tree")
    boxes = nodes.reshape(n, NODE_FLOATS)[:, :child_col].reshape(n, 6, WIDE)
    frontier, found, depth = np.array([root]), [], 1
    while frontier.size:
        if depth > MAX_WIDE_DEPTH:
            raise ValueError("prepared BVH: deeper than the traversal stack allows")
        if not np.isfinite(boxes[frontier]).all():  # (empty slots too: the builder writes lo 1, hi -1 there)
            raise ValueError("prepared BVH: a node box is not finite")
        refs = children[frontier].ravel()
        found.append(refs[(refs < 0) & (refs != EMPTY_REF)])
        frontier = refs[refs >= 0]
        depth += 1
    return np.concatenate(found) if found else np.zeros(0, np.int32)


def _check_leaves(leaves: np.ndarray, rows: np.ndarray, tris: np.ndarray, sph: np.ndarray) -> None:
    """Every leaf's packets inside ``rows`` (prims as rows of packet_width lanes), and every
    lane's primitive equal to this worker's geometry. In C where the refit extension is built
    (worker/bvh/_refit.c check_leaves: one pass without the GIL, ~10x the numpy check's speed,
    so a fetched 1.3M-triangle BVH is checked in ~0.03 s while the scene buffers are made);
    else with numpy, `_CHECK_LEAVES` leaves at a time. The same checks, the same messages."""
    if _compiled_check is not None:
        # in the order of their packets in prims: one sweep through it (the tree walk's order comes in a few
        # interleaved runs); on the 1.3M statue ~1 ms of sort for ~9 CPU-ms less of the check (~32 -> ~23)
        by_offset = np.argsort(~leaves.astype(np.int32) & ((1 << _OFFSET_BITS) - 1), kind="stable")
        leaf_bits = np.ascontiguousarray(leaves[by_offset], np.int32).view(np.float32)  # (the extension reads float32 buffers)
        flat = np.ascontiguousarray(rows).reshape(-1)
        _on_two_threads(lambda part: _compiled_check(part, flat, rows.shape[1], tris, sph), leaf_bits)
        return
    for at in range(0, len(leaves), _CHECK_LEAVES):
        _check_leaf_chunk(leaves[at : at + _CHECK_LEAVES], rows, tris, sph)


def _on_two_threads(check: Callable[[np.ndarray], None], leaves: np.ndarray) -> None:
    """``check`` of the first and the second half of ``leaves`` at once, the first on a helper
    thread (the compiled check lets the GIL go: the 1.3M-triangle statue's ~30 ms of gathers
    take about half the wall time where a core is free, the same CPU time), below
    `_TWO_THREAD_LEAVES` on this thread alone. The first half's error is raised as this
    thread's: a ValueError either way."""
    if len(leaves) < _TWO_THREAD_LEAVES:
        check(leaves)
        return
    mid = len(leaves) // 2
    failed: list[BaseException] = []

    def first_half() -> None:
        try:
            check(leaves[:mid])
        except BaseException as e:  # (handed to the caller's thread, which raises it)
            failed.append(e)

    helper = threading.Thread(target=first_half, name="clfarm-check-half", daemon=True)
    helper.start()
    try:
        check(leaves[mid:])
    finally:
        helper.join()
    if failed:
        raise failed[0]


def _check_leaf_chunk(leaves: np.ndarray, rows: np.ndarray, tris: np.ndarray, sph: np.ndarray) -> None:
    code = ~leaves.astype(np.int64) & 0x7FFFFFFF
    kind = code >> _KIND_SHIFT
    packets = ((code >> _PACKETS_SHIFT) & (_MAX_PACKETS - 1)) + 1
    offset = 2 * (code & ((1 << _OFFSET_BITS) - 1))
    if np.any((kind < 0) | (kind > 2)):
        raise ValueError("prepared BVH: a leaf of unknown kind")
    for k, n_rows in _LEAF_ROWS.items():
        mine = kind == k
        if not mine.any():
            continue
        if np.any(offset[mine] + packets[mine] * n_rows > len(rows)):
            raise ValueError("prepared BVH: a leaf reaches past the primitives")
        first = np.repeat(offset[mine], packets[mine])  # every packet's first row
        within = np.arange(first.size) - np.repeat(np.cumsum(packets[mine]) - packets[mine], packets[mine])
        first = first + within * n_rows
        _check_packets(k, first, rows, tris, sph)


def _ids(rows: np.ndarray, first: np.ndarray, row: int, count: int) -> np.ndarray:
    ids = rows[first + row].view(np.int32)
    if np.any((ids < 0) | (ids >= count)):
        raise ValueError("prepared BVH: a primitive id is out of range")
    return ids


def _same(rows: np.ndarray, first: np.ndarray, row: int, values: np.ndarray) -> None:
    """Rows row..row+2 of the packets (x, y, z per lane) equal ``values`` (packets, lanes, 3)."""
    for axis in range(3):
        if not np.array_equal(rows[first + row + axis].view(np.uint32), np.ascontiguousarray(values[..., axis]).view(np.uint32)):
            raise ValueError("prepared BVH: its primitives are not this geometry's")


def _check_packets(kind: int, first: np.ndarray, rows: np.ndarray, tris: np.ndarray, sph: np.ndarray) -> None:
    if kind == 0:
        t = tris[_ids(rows, first, ROW_TRI_ID, len(tris))]
        _same(rows, first, ROW_TRI_V0, t[..., 0, :])
        _same(rows, first, ROW_TRI_E1, t[..., 1, :] - t[..., 0, :])
        _same(rows, first, ROW_TRI_E2, t[..., 2, :] - t[..., 0, :])
    elif kind == 2:
        a = tris[_ids(rows, first, ROW_PAR_IDA, len(tris))]
        b = tris[_ids(rows, first, ROW_PAR_IDB, len(tris))]
        _same(rows, first, ROW_PAR_P0, a[..., 0, :])
        _same(rows, first, ROW_PAR_E1, a[..., 1, :] - a[..., 0, :])
        _same(rows, first, ROW_PAR_E2, b[..., 2, :] - a[..., 0, :])
    else:
        s = sph[_ids(rows, first, ROW_SPH_ID, len(sph))]
        _same(rows, first, ROW_SPH_C, s[..., :3])
        if not np.array_equal(rows[first + ROW_SPH_RADIUS].view(np.uint32), np.abs(s[..., 3]).view(np.uint32)):
            raise ValueError("prepared BVH: its primitives are not this geometry's")
