"""Host side of the intersection core: build the BVH of a scene's geometry and upload it.

    geo = GeometryBuffers.build(triangles, spheres)   # (n, 3, 3) and (m, 4) float32
    geo = GeometryBuffers.build(triangles, spheres, parallelograms=pairs)  # (k, 2) triangle indices
    dev = geo.upload(device)
    kernel(queue, gsize, lsize, *dev.kernel_args, ...other args)

Parallelograms: a pair (a, b) of triangles a = (p0, p1, p2), b = (p0, p2, p3) (bit-equal
shared vertices) of a planar quad with p2 = p1 + p3 - p0 (to PAR_CLOSURE_TOL) is
intersected as one primitive (kernels/geometry/parallelogram_intersector.cl): about half
the ray tests on rectangles, quads and boxes. Hits still report the triangle (a or b)
and its barycentrics, so nothing downstream knows. `find_parallelograms` picks the
valid pairs among candidates (worker/scene_compile.py proposes each rectangle, quad
and box face).

The kernel side is ``kernels/geometry/scene_intersect.cl``; ``kernel_args``
matches its ``GEOMETRY_PARAMS``:

    __global const float* geom_nodes, __global const float* geom_prims,
    int geom_root, int geom_n_triangles, int geom_n_spheres

`RayQueries` runs batches of closest-hit / any-hit rays through the core
(tests, benchmarks, tools).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from kernels.layout.kernel_args import GEOMETRY_PARAMS

from .bvh.build import BVH, EMPTY_REF, build_bvh
from .zero_copy import read_only_buffer

# Padding for empty buffers: OpenCL has no zero-sized buffers.
_DUMMY = np.zeros(64, np.float32)

# Largest closure error |p1 + p3 - p0 - p2|_1 of a parallelogram, relative to its edge
# scale |e1|_1 + |e2|_1 (16 float32 ulps): the float32 corners of a float64
# parallelogram within ~10 sizes of the origin. The intersector widens the tolerance of
# the far edges by twice that error, which keeps them watertight however large it is;
# the limit only keeps the shapes (and that widening) at the level of float rounding.
PAR_CLOSURE_TOL = 2.0**-20


def parallelogram_mask(triangles: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Which pairs (a, b) of `triangles` (n, 3, 3) float32 form a parallelogram the
    intersector takes: a = (p0, p1, p2), b = (p0, p2, p3) with a[0] == b[0] and
    a[2] == b[1] bit for bit, |p1 + p3 - p0 - p2|_1 <= PAR_CLOSURE_TOL (|e1|_1 + |e2|_1),
    and not degenerate (nonzero edge scale). Indices must be in range."""
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    t = np.asarray(triangles, np.float32).reshape(-1, 3, 3)
    if len(pairs) == 0:
        return np.zeros(0, bool)
    if pairs.min() < 0 or pairs.max() >= len(t):
        raise ValueError("parallelogram pairs index triangles out of range")
    a, b = t[pairs[:, 0]], t[pairs[:, 1]]
    shared = np.all(a[:, 0] == b[:, 0], axis=1) & np.all(a[:, 2] == b[:, 1], axis=1)
    p0, p1, p2, p3 = (x.astype(np.float64) for x in (a[:, 0], a[:, 1], a[:, 2], b[:, 2]))
    closure = np.abs((p1 + p3) - (p0 + p2)).sum(axis=1)
    scale = np.abs(p1 - p0).sum(axis=1) + np.abs(p3 - p0).sum(axis=1)
    return shared & (scale > 0) & (closure <= PAR_CLOSURE_TOL * scale) & (pairs[:, 0] != pairs[:, 1])


def find_parallelograms(triangles: np.ndarray, candidates: np.ndarray | None = None) -> np.ndarray:
    """(k, 2) int32: the candidate pairs (a, b) that pass `parallelogram_mask` and are the
    first passing pair of both their triangles (so each triangle is in one pair at most).
    candidates default to the consecutive pairs (2i, 2i + 1), then (2i + 1, 2i), as the
    triangle pairs of quads come (either winding)."""
    t = np.asarray(triangles, np.float32).reshape(-1, 3, 3)
    if candidates is None:
        i = np.arange(len(t) // 2) * 2
        candidates = np.concatenate([np.stack([i, i + 1], 1), np.stack([i + 1, i], 1)])
    cand = np.asarray(candidates, np.int64).reshape(-1, 2)
    cand = cand[parallelogram_mask(t, cand)]
    flat = cand.reshape(-1)
    first = np.zeros(flat.size, bool)
    first[np.unique(flat, return_index=True)[1]] = True
    return cand[first[0::2] & first[1::2]].astype(np.int32).reshape(-1, 2)


def geometry_bounds(tris: np.ndarray, sph: np.ndarray) -> np.ndarray:
    """(2, 3) float32 world AABB of (n, 3, 3) triangles and (m, 4) spheres (zeros when empty)."""
    lo = np.full(3, np.inf, np.float32)
    hi = np.full(3, -np.inf, np.float32)
    if len(tris):
        flat = tris.reshape(-1, 3)
        # per column: a (n, 3) reduction along axis 0 runs 3-long inner loops (~13x slower)
        lo = np.minimum(lo, np.array([flat[:, a].min() for a in range(3)], np.float32))
        hi = np.maximum(hi, np.array([flat[:, a].max() for a in range(3)], np.float32))
    if len(sph):
        r = np.abs(sph[:, 3:4])
        lo = np.minimum(lo, (sph[:, :3] - r).min(axis=0))
        hi = np.maximum(hi, (sph[:, :3] + r).max(axis=0))
    return np.stack([lo, hi]) if (len(tris) or len(sph)) else np.zeros((2, 3), np.float32)


class GeometryArgs(list):
    """The kernel arguments of GEOMETRY_PARAMS (a list), with ``n_primitives``: how many
    primitives the BVH holds (parallelograms count once, as their ray tests do), and
    ``build_options``: what a program that reads them must be built with."""

    n_primitives: int = 0
    build_options: tuple[str, ...] = ()


@dataclass
class DeviceGeometry:
    """The uploaded geometry; ``kernel_args`` go first in a kernel's arguments."""

    nodes: object  # cl.Buffer
    prims: object  # cl.Buffer
    root: int
    n_triangles: int
    n_spheres: int
    nbytes: int
    kernel_args: GeometryArgs = field(default_factory=GeometryArgs)
    n_parallelograms: int = 0

    @property
    def n_primitives(self) -> int:
        return self.n_triangles - self.n_parallelograms + self.n_spheres


@dataclass
class GeometryBuffers:
    bvh: BVH
    n_triangles: int
    n_spheres: int
    # (2, 3) world AABB of everything (zeros when empty), or what computes it on first use (`bounds`)
    bounds_made: np.ndarray | Callable[[], np.ndarray]
    build_seconds: float  # host BVH build, including input checks and conversion
    parallelograms: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int32))  # (k, 2) triangle pairs
    host_dropped: bool = False  # drop_host_buffers() was called: the BVH lives on the device only

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float32 world AABB of the triangles and spheres (zeros when empty), made on first
        use: only the photon tracer reads it, and on 1.3M triangles it is a ~20 ms pass over them
        that the BVH's thread no longer makes before the first tile. A renderer points it at the
        device's copy of the triangles once it holds one (`bounds_from`): the same values, so the
        same bounds, without keeping the builder's input alive for it."""
        if callable(self.bounds_made):
            self.bounds_made = self.bounds_made()
        return self.bounds_made

    def bounds_from(self, triangles: np.ndarray, spheres: np.ndarray) -> None:
        """Make `bounds`, if not made yet, from these (n, 3, 3) triangles and (m, 4) spheres when
        first read: the same values as the ones the geometry was built from (any strides)."""
        if callable(self.bounds_made):
            self.bounds_made = functools.partial(geometry_bounds, triangles, spheres)

    @classmethod
    def build(cls, triangles: np.ndarray, spheres: np.ndarray, parallelograms: np.ndarray | None = None, **bvh_options) -> GeometryBuffers:
        """triangles: (n, 3, 3) float32 world-space vertices (n may be 0);
        spheres: (m, 4) float32 rows (cx, cy, cz, radius) (m may be 0);
        parallelograms: (k, 2) triangle index pairs (a, b), each intersected as one
        parallelogram; every pair must pass `parallelogram_mask` (ValueError otherwise;
        `find_parallelograms` selects such pairs), each triangle in one pair at most."""
        t0 = time.perf_counter()
        tris = np.zeros((0, 3, 3), np.float32) if triangles is None or np.size(triangles) == 0 else np.asarray(triangles, np.float32)
        if tris.ndim == 2 and tris.shape[1] == 9:
            tris = tris.reshape(-1, 3, 3)
        sph = np.zeros((0, 4), np.float32) if spheres is None or np.size(spheres) == 0 else np.asarray(spheres, np.float32)
        pairs = np.zeros((0, 2), np.int32)
        if parallelograms is not None and np.size(parallelograms):
            pairs = np.asarray(parallelograms)
            if pairs.ndim != 2 or pairs.shape[1] != 2 or not np.issubdtype(pairs.dtype, np.integer):
                raise ValueError(f"parallelograms must be integer pairs of shape (k, 2), got {pairs.dtype} {pairs.shape}")
            if tris.ndim != 3 or tris.shape[1:] != (3, 3):
                raise ValueError(f"triangles must have shape (n, 3, 3), got {tris.shape}")
            if not parallelogram_mask(tris, pairs).all():
                raise ValueError(
                    "parallelograms: a pair is not two triangles (p0, p1, p2), (p0, p2, p3) " "of a parallelogram (see parallelogram_mask)"
                )
            pairs = np.ascontiguousarray(pairs, np.int32)
            if len(np.unique(pairs)) != pairs.size:
                raise ValueError("parallelograms: a triangle is in two pairs")
        bvh = build_bvh(tris, sph, pairs=pairs if len(pairs) else None, **bvh_options)  # checks shapes and finiteness
        tris, sph = tris.reshape(-1, 3, 3), sph.reshape(-1, 4)
        return cls(
            bvh=bvh,
            n_triangles=len(tris),
            n_spheres=len(sph),
            bounds_made=functools.partial(geometry_bounds, tris, sph),
            build_seconds=time.perf_counter() - t0,
            parallelograms=pairs,
        )

    @classmethod
    def from_bvh(cls, bvh: BVH, triangles: np.ndarray, spheres: np.ndarray, parallelograms: np.ndarray) -> GeometryBuffers:
        """The geometry of a BVH built before (worker/bvh_sharing.py: fetched and checked against
        these triangles and spheres), without building it again."""
        tris = np.asarray(triangles, np.float32).reshape(-1, 3, 3)
        sph = np.asarray(spheres, np.float32).reshape(-1, 4)
        pairs = np.ascontiguousarray(np.asarray(parallelograms).reshape(-1, 2), np.int32)
        return cls(
            bvh=bvh,
            n_triangles=len(tris),
            n_spheres=len(sph),
            bounds_made=functools.partial(geometry_bounds, tris, sph),
            build_seconds=0.0,
            parallelograms=pairs,
        )

    @property
    def n_parallelograms(self) -> int:
        return len(self.parallelograms)

    @property
    def n_primitives(self) -> int:
        """Primitives of the BVH: unpaired triangles, parallelograms and spheres."""
        return self.n_triangles - self.n_parallelograms + self.n_spheres

    @property
    def packet_width(self) -> int:
        return self.bvh.packet_width

    def build_options(self) -> tuple[str, ...]:
        """Compiler options a program including scene_intersect.cl needs for this geometry
        (empty for the default packet width)."""
        return () if self.bvh.packet_width == 8 else (f"-DGEOM_PACKET_W={self.bvh.packet_width}",)

    def drop_host_buffers(self) -> None:
        """Let go of the host BVH arrays once they are on the device (the buffers hold what
        they read: on a CPU device the aligned arrays themselves, worker/zero_copy.py; the
        builder's unaligned output is freed here). `upload` refuses afterwards; the
        statistics and bounds stay."""
        self.bvh.nodes = self.bvh.prims = np.zeros(0, np.float32)
        self.host_dropped = True

    def upload(self, device, masks: np.ndarray | None = None, drop_host: bool = False) -> DeviceGeometry:
        """The BVH on the device; `masks` the scene's alpha masks (worker/alpha_masks.py), read
        only by programs built with -DGEOM_ALPHA_MASKS (`alpha_mask_options`). ``drop_host``:
        `drop_host_buffers` as it goes, each host array let go once its buffer holds it (the
        builder's arrays are copied to aligned ones: one at a time, not both at once)."""
        if self.host_dropped:
            raise RuntimeError("the host BVH buffers were dropped after the first upload")

        # the kernels load node rows and packets as aligned float8 vectors
        if int(device.device.mem_base_addr_align) < 256:
            raise RuntimeError("the OpenCL device aligns buffers to less than 32 bytes")
        # over the host arrays (worker/zero_copy.py): on PoCL no second copy; aligned ones are used as they are
        nodes = self.bvh.nodes if self.bvh.nodes.size else _DUMMY
        nb = read_only_buffer(device.ctx, nodes, np.float32)
        if drop_host:
            self.bvh.nodes = np.zeros(0, np.float32)
        prims = self.bvh.prims if self.bvh.prims.size else _DUMMY
        pb = read_only_buffer(device.ctx, prims, np.float32)
        if drop_host:
            self.drop_host_buffers()
        mask_data = np.ascontiguousarray(masks, np.float32) if masks is not None and masks.size else _DUMMY
        mb = read_only_buffer(device.ctx, mask_data, np.float32)
        args = GeometryArgs(
            GEOMETRY_PARAMS.bind(
                {
                    "nodes": nb,
                    "prims": pb,
                    "masks": mb,
                    "root": np.int32(self.bvh.root),
                    "n_triangles": np.int32(self.n_triangles),
                    "n_spheres": np.int32(self.n_spheres),
                }
            )
        )
        args.n_primitives = self.n_primitives
        args.build_options = alpha_mask_options(masks)
        return DeviceGeometry(
            nodes=nb,
            prims=pb,
            root=self.bvh.root,
            n_triangles=self.n_triangles,
            n_spheres=self.n_spheres,
            nbytes=int(nb.size) + int(pb.size) + (mask_data.nbytes if mask_data is not _DUMMY else 0),
            kernel_args=args,
            n_parallelograms=self.n_parallelograms,
        )

    @property
    def is_empty(self) -> bool:
        return self.bvh.root == EMPTY_REF


def alpha_mask_options(masks: np.ndarray | None) -> tuple[str, ...]:
    """The build option of programs whose queries skip cut-out hits: only scenes with masks."""
    return ("-DGEOM_ALPHA_MASKS",) if masks is not None and masks.size else ()


class RayQueries:
    """Closest-hit and any-hit queries for batches of rays (kernels/geometry/trace_rays.cl)."""

    def __init__(self, device, geometry: GeometryBuffers, options: tuple[str, ...] = (), masks: np.ndarray | None = None):
        """masks: the scene's alpha masks (worker/alpha_masks.py): the queries skip cut-out hits."""
        import pyopencl as cl

        import kernels

        self.device = device
        self.geometry = geometry
        self.dev_geometry = geometry.upload(device, masks)
        opts = tuple(options) + geometry.build_options() + alpha_mask_options(masks)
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
        return (
            n,
            cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=org),
            cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=dirs),
        )

    def upload_rays(self, origins, directions, tmax=3.0e38):
        """Device buffers for a ray batch, to time queries without the transfers."""
        return self._rays(origins, directions, tmax)

    def closest_buffers(self, rays, out=None):
        import pyopencl as cl

        n, ob, db = rays
        if out is None:
            out = cl.Buffer(self.device.ctx, cl.mem_flags.WRITE_ONLY, max(n, 1) * 16)
        self._closest(
            self.device.queue,
            (self.device.global_size(n),),
            (self.device.local_size,),
            *self.dev_geometry.kernel_args,
            ob,
            db,
            np.int32(n),
            out,
        )
        return out

    def occluded_buffers(self, rays, out=None):
        import pyopencl as cl

        n, ob, db = rays
        if out is None:
            out = cl.Buffer(self.device.ctx, cl.mem_flags.WRITE_ONLY, max(n, 1) * 4)
        self._occluded(
            self.device.queue,
            (self.device.global_size(n),),
            (self.device.local_size,),
            *self.dev_geometry.kernel_args,
            ob,
            db,
            np.int32(n),
            out,
        )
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
