"""A sequence frame's BVH on the device: reused, refit or built (the worker's `GeometryCache` holds them).

Each frame of a sequence is a still scene; its geometry in world space decides
what its BVH costs (`SceneRenderer` asks, worker/render.py):

* **reused**: a resident BVH of exactly this geometry (the same content key,
  worker/scene_cache.py `geometry_key`): a camera-, light- or material-only frame;
* **refit**: a resident BVH of the same topology (the same triangles, spheres and
  parallelogram pairs in the same order, worker/bvh/refit.py `topology_key`),
  whose shapes moved between the frames: its tree is refit to the new positions
  (worker/bvh/refit.py), unless the refit tree's SAH cost exceeds the last
  *built* tree's by ``max_sah_ratio`` (setting ``bvh_refit_max_sah_ratio``): the
  shapes moved so far that the old splits no longer fit, and the frame builds;
* **built**: anything else (the first frame, a topology that changed, a frame
  with record lanes other than moving triangles': ellipsoids, moving spheres,
  alpha-masked primitives, disks). A frame whose triangles move while the shutter
  is open refits too: its topology includes which triangles move and the time
  steps, and the refit writes their segments' boxes and records again.

A refit tree is uploaded whole on a CPU device (the buffers are over the host
arrays, worker/zero_copy.py: nothing is copied at all); on a device with memory
of its own only the changed ranges go over the bus: the source's buffers are
copied on the device and the ranges the refit changed are written into the copy
(`upload`). The source's buffers stay as they are: the previous frame's renderer
may still render a tile with them.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from kernels.layout.kernel_args import GEOMETRY_PARAMS

from .bvh.build import SphereTreeInput, sphere_tree_input
from .bvh.moving_triangles import MovingTriangles
from .bvh.refit import AVAILABLE as refit_available
from .bvh.refit import Refitted, refit_bvh, sah_cost
from .geometry import DeviceGeometry, GeometryArgs, GeometryBuffers

log = logging.getLogger("clfarm.worker.bvh")

# Writes of a patched upload at most: PoCL and GPU drivers spend ~10 µs-1 ms per enqueue, so
# ranges close to each other go as one (what lies between is written again, unchanged).
MAX_UPLOAD_SPANS = 64


@dataclass
class ResidentGeometry:
    """A BVH on the device and what a refit of it needs (a `GeometryCache` item)."""

    geometry: GeometryBuffers
    device: DeviceGeometry
    topology: str  # worker/bvh/refit.py topology_key
    sah: float  # this tree's SAH cost
    built_sah: float  # the SAH cost of the tree as last built (a refit's yardstick)
    refits: int = 0  # refits since that build


@dataclass
class PreparedGeometry:
    """What the BVH thread made for a frame: a built tree or a refit one, before upload."""

    geometry: GeometryBuffers
    refit: Refitted | None  # None: built (or fetched)
    sah: float
    built_sah: float
    seconds: float  # the build's or refit's (the refit's includes its SAH; a refused refit's, the build's too)
    source: ResidentGeometry | None = None
    refits: int = 0


def built(build: Callable[[], GeometryBuffers], t0: float | None = None) -> PreparedGeometry:
    """A built tree (``build()``: worker/bvh_sharing.py build_or_fetch), with its SAH cost."""
    t0 = time.perf_counter() if t0 is None else t0
    geo = build()
    bvh = geo.bvh
    sah = sah_cost(bvh.nodes, bvh.root, bvh.packet_width) if refit_available else float("inf")
    return PreparedGeometry(geometry=geo, refit=None, sah=sah, built_sah=sah, seconds=time.perf_counter() - t0)


def refit_or_build(
    source: ResidentGeometry,
    triangles: np.ndarray,
    spheres: np.ndarray,
    parallelograms: np.ndarray,
    max_sah_ratio: float,
    build: Callable[[], GeometryBuffers],
    moving_triangles: MovingTriangles | None = None,
) -> PreparedGeometry:
    """``source``'s tree refit to this geometry (of the same topology), or a build when the refit
    tree's SAH cost is above ``max_sah_ratio`` times the last built tree's (or the tree cannot be
    refit: a ValueError of the refit, logged). ``moving_triangles``: the frame's triangles that move
    while the shutter is open (their segments' boxes and records are the builder's of this frame)."""
    t0 = time.perf_counter()
    bvh = source.geometry.bvh
    try:
        nodes = host_array(source.device.nodes)
        prims = host_array(source.device.prims)
        lanes = _moving_lanes(triangles, spheres, parallelograms, moving_triangles)
        r = refit_bvh(nodes, prims, source.device.root, bvh.packet_width, triangles, spheres, stats=bvh.stats, lanes=lanes)
    except ValueError as e:
        log.warning("BVH refit refused (%s): building it", e)
        return built(build, t0)
    sah = sah_cost(r.bvh.nodes, r.bvh.root, r.bvh.packet_width)
    if sah > max_sah_ratio * source.built_sah:
        log.info(
            "BVH refit's SAH cost %.2f is %.2fx the last build's %.2f (over bvh_refit_max_sah_ratio %.2f): rebuilding",
            sah,
            sah / source.built_sah if source.built_sah else float("inf"),
            source.built_sah,
            max_sah_ratio,
        )
        return built(build, t0)
    geo = GeometryBuffers.from_bvh(r.bvh, triangles, spheres, parallelograms)
    geo.build_seconds = r.stats["refit_seconds"]
    return PreparedGeometry(
        geometry=geo,
        refit=r,
        sah=sah,
        built_sah=source.built_sah,
        seconds=time.perf_counter() - t0,
        source=source,
        refits=source.refits + 1,
    )


def _moving_lanes(triangles, spheres, parallelograms, moving: MovingTriangles | None) -> SphereTreeInput | None:
    """The builder's sphere-tree input of a frame with moving triangles (None without: no record lanes)."""
    if moving is None or not len(moving):
        return None
    tris = np.asarray(triangles, np.float32).reshape(-1, 3, 3)
    sph = np.asarray(spheres, np.float32).reshape(-1, 4)
    pairs = np.ascontiguousarray(np.asarray(parallelograms).reshape(-1, 2), np.int32)
    return sphere_tree_input(tris, sph, pairs if len(pairs) else None, None, None, moving, None)


def host_array(buf) -> np.ndarray:
    """The host array a geometry buffer was made over (worker/zero_copy.py read_only_buffer and
    `upload`'s patched buffers keep it: ``host_array``), as float32."""
    arr = getattr(buf, "host_array", None)
    if arr is None:
        raise ValueError("the resident BVH keeps no host copy")
    return np.asarray(arr).view(np.float32).reshape(-1)


def upload(prepared: PreparedGeometry, device, masks: np.ndarray | None = None, patch: bool | None = None) -> DeviceGeometry:
    """The prepared tree on the device. A built one (or any on a CPU device) is uploaded as
    GeometryBuffers.upload does; a refit one on a device with memory of its own (``patch``; by
    default: not a CPU device) as a device copy of its source's buffers with the changed ranges
    written into it."""
    geo = prepared.geometry
    if patch is None:
        patch = not _is_cpu(device)
    if prepared.refit is None or prepared.source is None or not patch or (masks is not None and masks.size):
        return geo.upload(device, masks, drop_host=True)
    r, src = prepared.refit, prepared.source.device
    nodes = _patched(device, src.nodes, r.bvh.nodes, r.node_spans) if r.bvh.nodes.size else src.nodes
    prims = _patched(device, src.prims, r.bvh.prims, r.prim_spans) if r.bvh.prims.size else src.prims
    values = dict(zip(GEOMETRY_PARAMS.names, src.kernel_args, strict=True))
    values.update(nodes=nodes, prims=prims)
    args = GeometryArgs(GEOMETRY_PARAMS.bind(values))
    args.n_primitives = src.kernel_args.n_primitives
    args.build_options = src.kernel_args.build_options
    geo.drop_host_buffers()  # (the patched buffers keep them: the next frame's refit reads them)
    return DeviceGeometry(
        nodes=nodes,
        prims=prims,
        root=src.root,
        n_triangles=src.n_triangles,
        n_spheres=src.n_spheres,
        nbytes=src.nbytes,
        kernel_args=args,
        n_parallelograms=src.n_parallelograms,
    )


def _is_cpu(device) -> bool:
    import pyopencl as cl

    return bool(device.device.type & cl.device_type.CPU)


def coalesce(spans: np.ndarray, max_spans: int = MAX_UPLOAD_SPANS) -> np.ndarray:
    """``spans`` ((k, 2) sorted, disjoint [start, end)) as at most ``max_spans`` ranges that cover
    them: the smallest gaps are closed first."""
    spans = np.asarray(spans, np.int64).reshape(-1, 2)
    if len(spans) <= max_spans:
        return spans
    gaps = spans[1:, 0] - spans[:-1, 1]
    keep = np.sort(np.argsort(gaps, kind="stable")[len(gaps) - (max_spans - 1) :])  # the widest gaps stay gaps
    starts = np.concatenate([[spans[0, 0]], spans[keep + 1, 0]])
    ends = np.concatenate([spans[keep, 1], [spans[-1, 1]]])
    return np.stack([starts, ends], 1)


def _patched(device, source_buf, host: np.ndarray, spans: np.ndarray):
    """A new read-only buffer: ``source_buf`` copied on the device, then ``host``'s ``spans`` written."""
    import pyopencl as cl

    host.flags.writeable = False  # the buffer's host copy from now on (the next refit's source)
    buf = cl.Buffer(device.ctx, cl.mem_flags.READ_ONLY, size=host.nbytes)
    cl.enqueue_copy(device.queue, buf, source_buf, byte_count=host.nbytes)
    for start, end in coalesce(spans):
        cl.enqueue_copy(device.queue, buf, host[start:end], dst_offset=4 * int(start), is_blocking=False)
    device.queue.finish()  # (the host ranges are views: written before they may go)
    setattr(buf, "host_array", host)  # noqa: B010 (as zero_copy.read_only_buffer: pyopencl declares no such field)
    return buf
