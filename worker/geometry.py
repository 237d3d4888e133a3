"""Host side of the intersection core: build the BVH of a scene's geometry and upload it.

    geo = GeometryBuffers.build(triangles, spheres)   # (n, 3, 3) and (m, 4) float32
    dev = geo.upload(device)
    kernel(queue, gsize, lsize, *dev.kernel_args, ...other args)

The kernel side is ``kernels/geometry/scene_intersect.cl``; ``kernel_args``
matches its ``GEOMETRY_PARAMS``:

    __global const float* geom_nodes, __global const float* geom_prims,
    int geom_root, int geom_n_triangles, int geom_n_spheres

`RayQueries` runs batches of closest-hit / any-hit rays through the core
(tests, benchmarks, tools).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .bvh.build import BVH, EMPTY_REF, build_bvh

# Padding for empty buffers: OpenCL has no zero-sized buffers.
_DUMMY = np.zeros(64, np.float32)


@dataclass
class DeviceGeometry:
    """The uploaded geometry; ``kernel_args`` go first in a kernel's arguments."""

    nodes: object  # cl.Buffer
    prims: object  # cl.Buffer
    root: int
    n_triangles: int
    n_spheres: int
    nbytes: int
    kernel_args: list = field(default_factory=list)


@dataclass
class GeometryBuffers:
    bvh: BVH
    n_triangles: int
    n_spheres: int
    bounds: np.ndarray     # (2, 3) world AABB of everything (zeros when empty)
    build_seconds: float   # host BVH build, including input checks and conversion

    @classmethod
    def build(cls, triangles: np.ndarray, spheres: np.ndarray, **bvh_options) -> "GeometryBuffers":
        """triangles: (n, 3, 3) float32 world-space vertices (n may be 0);
        spheres: (m, 4) float32 rows (cx, cy, cz, radius) (m may be 0)."""
        t0 = time.perf_counter()
        tris = np.zeros((0, 3, 3), np.float32) if triangles is None or np.size(triangles) == 0 else np.asarray(triangles, np.float32)
        if tris.ndim == 2 and tris.shape[1] == 9:
            tris = tris.reshape(-1, 3, 3)
        sph = np.zeros((0, 4), np.float32) if spheres is None or np.size(spheres) == 0 else np.asarray(spheres, np.float32)
        bvh = build_bvh(tris, sph, **bvh_options)  # checks shapes and finiteness
        tris, sph = tris.reshape(-1, 3, 3), sph.reshape(-1, 4)
        lo = np.full(3, np.inf, np.float32)
        hi = np.full(3, -np.inf, np.float32)
        if len(tris):
            flat = tris.reshape(-1, 3)
            lo = np.minimum(lo, flat.min(axis=0))
            hi = np.maximum(hi, flat.max(axis=0))
        if len(sph):
            r = np.abs(sph[:, 3:4])
            lo = np.minimum(lo, (sph[:, :3] - r).min(axis=0))
            hi = np.maximum(hi, (sph[:, :3] + r).max(axis=0))
        bounds = np.stack([lo, hi]) if (len(tris) or len(sph)) else np.zeros((2, 3), np.float32)
        return cls(bvh=bvh, n_triangles=len(tris), n_spheres=len(sph), bounds=bounds, build_seconds=time.perf_counter() - t0)

    @property
    def packet_width(self) -> int:
        return self.bvh.packet_width

    def build_options(self) -> tuple[str, ...]:
        """Compiler options a program including scene_intersect.cl needs for this geometry
        (empty for the default packet width)."""
        return () if self.bvh.packet_width == 8 else (f"-DGEOM_PACKET_W={self.bvh.packet_width}",)

    def upload(self, device) -> DeviceGeometry:
        import pyopencl as cl

        # the kernels load node rows and packets as aligned float8 vectors
        if int(device.device.mem_base_addr_align) < 256:
            raise RuntimeError("the OpenCL device aligns buffers to less than 32 bytes")
        mf = cl.mem_flags
        nodes = self.bvh.nodes if self.bvh.nodes.size else _DUMMY
        prims = self.bvh.prims if self.bvh.prims.size else _DUMMY
        nb = cl.Buffer(device.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=nodes)
        pb = cl.Buffer(device.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=prims)
        args = [nb, pb, np.int32(self.bvh.root), np.int32(self.n_triangles), np.int32(self.n_spheres)]
        return DeviceGeometry(
            nodes=nb, prims=pb, root=self.bvh.root, n_triangles=self.n_triangles, n_spheres=self.n_spheres,
            nbytes=nodes.nbytes + prims.nbytes, kernel_args=args,
        )

    @property
    def is_empty(self) -> bool:
        return self.bvh.root == EMPTY_REF


class RayQueries:
    """Closest-hit and any-hit queries for batches of rays (kernels/geometry/trace_rays.cl)."""

    def __init__(self, device, geometry: GeometryBuffers, options: tuple[str, ...] = ()):
        import pyopencl as cl

        import kernels

        self.device = device
        self.geometry = geometry
        self.dev_geometry = geometry.upload(device)
        opts = tuple(options) + geometry.build_options()
        program = device.program(kernels.source("geometry/trace_rays.cl"), opts)
        self._closest = cl.Kernel(program, "trace_closest")
        self._occluded = cl.Kernel(program, "trace_occluded")

    def _rays(self, origins, directions, tmax):
        import pyopencl as cl

        o = np.asarray(origins, np.float32).reshape(-1, 3)
        d = np.asarray(directions, np.float32).reshape(-1, 3)
        n = len(o)
        org = np.empty((max(n, 1), 4), np.float32)
        org[:n, :3] = o
        org[:n, 3] = tmax if np.ndim(tmax) == 0 else np.asarray(tmax, np.float32).reshape(-1)
        dirs = np.zeros((max(n, 1), 4), np.float32)
        dirs[:n, :3] = d
        mf = cl.mem_flags
        ctx = self.device.ctx
        return n, cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=org), cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=dirs)

    def upload_rays(self, origins, directions, tmax=3.0e38):
        """Device buffers for a ray batch, to time queries without the transfers."""
        return self._rays(origins, directions, tmax)

    def closest_buffers(self, rays, out=None):
        import pyopencl as cl

        n, ob, db = rays
        if out is None:
            out = cl.Buffer(self.device.ctx, cl.mem_flags.WRITE_ONLY, max(n, 1) * 16)
        self._closest(self.device.queue, (self.device.global_size(n),), (self.device.local_size,),
                      *self.dev_geometry.kernel_args, ob, db, np.int32(n), out)
        return out

    def occluded_buffers(self, rays, out=None):
        import pyopencl as cl

        n, ob, db = rays
        if out is None:
            out = cl.Buffer(self.device.ctx, cl.mem_flags.WRITE_ONLY, max(n, 1) * 4)
        self._occluded(self.device.queue, (self.device.global_size(n),), (self.device.local_size,),
                       *self.dev_geometry.kernel_args, ob, db, np.int32(n), out)
        return out

    def closest(self, origins, directions, tmax=3.0e38):
        """(t, u, v, prim) arrays; misses have t = -1 and prim = INT32_MIN."""
        import pyopencl as cl

        rays = self._rays(origins, directions, tmax)
        n = rays[0]
        out = self.closest_buffers(rays)
        res = np.empty((max(n, 1), 4), np.float32)
        cl.enqueue_copy(self.device.queue, res, out)
        res = res[:n]
        return res[:, 0].copy(), res[:, 1].copy(), res[:, 2].copy(), res[:, 3].copy().view(np.int32)

    def occluded(self, origins, directions, tmax=3.0e38) -> np.ndarray:
        import pyopencl as cl

        rays = self._rays(origins, directions, tmax)
        n = rays[0]
        out = self.occluded_buffers(rays)
        res = np.empty(max(n, 1), np.int32)
        cl.enqueue_copy(self.device.queue, res, out)
        return res[:n].astype(bool)
