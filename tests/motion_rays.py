"""Rays at their own times through a BVH of moving primitives (the motion tests' shared tracer): the
kernel TRACE_AT of tests/test_motion_blur_mesh.py, closest hit and occlusion per ray."""

from __future__ import annotations

import numpy as np
from geometry_kernels import device

import kernels
from tests.test_motion_blur_mesh import TRACE_AT
from worker.bvh.ellipsoids import MovingSpheres
from worker.geometry import GeometryBuffers


def trace_at(
    spheres: np.ndarray, ms: MovingSpheres | None, o: np.ndarray, d: np.ndarray, times: np.ndarray, **geometry
) -> tuple[np.ndarray, np.ndarray]:
    """(closest hits (t, u, v, prim bits) (n, 4), occluded (n,)) of rays at their times through a BVH of the spheres
    (``geometry``: ``triangles`` and the builder's other inputs, disks: tests/test_motion_disks.py)."""
    import pyopencl as cl

    dev = device()
    triangles = geometry.pop("triangles", np.zeros((0, 3, 3), np.float32))
    geo = GeometryBuffers.build(triangles, spheres, moving_spheres=ms, **geometry).upload(dev)
    n = len(o)
    org = np.concatenate([o, np.full((n, 1), 3.0e38, np.float32)], 1).astype(np.float32)
    dirs = np.concatenate([d, times[:, None]], 1).astype(np.float32)
    mf = cl.mem_flags
    ob = cl.Buffer(dev.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=org)
    db = cl.Buffer(dev.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=dirs)
    out, occ = np.empty((n, 4), np.float32), np.empty(n, np.int32)
    outb, occb = cl.Buffer(dev.ctx, mf.WRITE_ONLY, out.nbytes), cl.Buffer(dev.ctx, mf.WRITE_ONLY, occ.nbytes)
    prog = dev.program(kernels.source_from_text(TRACE_AT), tuple(geo.kernel_args.build_options))
    size = (dev.global_size(n),), (dev.local_size,)
    cl.Kernel(prog, "trace_at")(dev.queue, *size, *geo.kernel_args, ob, db, np.int32(n), outb, occb)
    cl.enqueue_copy(dev.queue, out, outb)
    cl.enqueue_copy(dev.queue, occ, occb)
    return out, occ
