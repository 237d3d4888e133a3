"""Helpers of the intersection-core tests: float64 reference intersectors, test
kernels that run the device intersectors on (ray, primitive) pairs, closed meshes.

Plain helpers, no fixtures (tests/conftest.py belongs to the whole suite).
"""

from __future__ import annotations

import numpy as np

import kernels
from worker.bvh.build import parallelogram_packets, sphere_packets, triangle_packets

F32_EPS = np.float32(2.0**-24)

PAIR_KERNELS = r"""
#include "geometry/scene_intersect.cl"

// every (ray, primitive) pair of a triangle (tri) or parallelogram (par) packet list:
// closest (t, u, v, prim) and any-hit flag, plus the raw unnormalised barycentrics of
// lane 0 (after making det positive) and the tolerance (parallelograms: prim is the
// triangle id 2j or 2j + 1 of the half that was hit)
#define EDGE_PAIRS_KERNEL(kind, ROWS)                                                                      \
__kernel void kind##_pairs(__global const float* restrict packets, int n_prim,                                  \
                           __global const float4* restrict org, __global const float4* restrict dir, int n_rays,\
                           __global float4* restrict out, __global int* restrict any_out,                       \
                           __global float4* restrict raw) {                                                     \
    const int gid = get_global_id(0);                                                                           \
    if (gid >= n_prim * n_rays) return;                                                                         \
    const int r = gid / n_prim, j = gid - r * n_prim;                                                           \
    const float3 o = org[r].xyz, d = dir[r].xyz;                                                                \
    const float tmax = org[r].w;                                                                                \
    const float dsc = fabs(d.x) + fabs(d.y) + fabs(d.z);                                                        \
    __global const float* pk = packets + (size_t)j * ROWS * GEOM_PACKET_W;                                      \
    float t = tmax, u = 0.0f, v = 0.0f;                                                                         \
    int prim = -1;                                                                                              \
    const bool hit = kind##_packet_closest(pk, o, d, dsc, &t, &u, &v, &prim);                                   \
    out[gid] = hit ? (float4)(t, u, v, as_float(prim)) : (float4)(-1.0f, 0.0f, 0.0f, as_float(-1));             \
    any_out[gid] = kind##_packet_any(pk, o, d, dsc, tmax) ? 1 : 0;                                              \
    const mt_pkHit h = kind##_packet_test(pk, o, d, dsc);                                                      \
    raw[gid] = (float4)(h.uu.s0, h.vv.s0, h.det.s0, h.tol.s0);                                                  \
}

EDGE_PAIRS_KERNEL(tri, TRI_ROWS)
EDGE_PAIRS_KERNEL(par, PAR_ROWS)

__kernel void sph_pairs(__global const float* restrict packets, int n_prim,
                        __global const float4* restrict org, __global const float4* restrict dir, int n_rays,
                        __global float4* restrict out, __global int* restrict any_out) {
    const int gid = get_global_id(0);
    if (gid >= n_prim * n_rays) return;
    const int r = gid / n_prim, j = gid - r * n_prim;
    const float3 o = org[r].xyz, d = dir[r].xyz;
    const float tmax = org[r].w;
    const float a = dot(d, d);
    __global const float* pk = packets + (size_t)j * SPH_ROWS * GEOM_PACKET_W;
    float t = tmax, u = 0.0f, v = 0.0f;
    int prim = 0;
    const bool hit = sph_packet_closest(pk, o, d, a, 1.0f / a, 0.0f, &t, &prim, &u, &v);
    out[gid] = hit ? (float4)(t, 0.0f, 0.0f, as_float(prim)) : (float4)(-1.0f, 0.0f, 0.0f, as_float(0));
    any_out[gid] = sph_packet_any(pk, o, d, a, 1.0f / a, 0.0f, tmax) ? 1 : 0;
}
"""


def ray_records(o, d, tmax) -> tuple[np.ndarray, np.ndarray]:
    """The rays as the test kernels read them: (origin, tmax) and (direction, 0) float4s."""
    n = len(o)
    org = np.zeros((n, 4), np.float32)
    org[:, :3] = o
    org[:, 3] = tmax
    dirs = np.zeros((n, 4), np.float32)
    dirs[:, :3] = d
    return org, dirs


def _ray_buffers(ctx, o, d, tmax):
    import pyopencl as cl

    org, dirs = ray_records(o, d, tmax)
    mf = cl.mem_flags
    return (cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=org), cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=dirs))


def run_pairs(device, kind, prims, o, d, tmax=3.0e38, options=()):
    """Device results for every (ray, primitive) pair, arrays of shape (n_rays, n_prims):
    kind 'tri' (triangles) and 'par' (parallelograms by 4 corners): t (-1 miss), u, v, prim,
    any, raw (uu, vv, det, tol);  kind 'sph': t, prim, any."""
    import pyopencl as cl

    o = np.asarray(o, np.float32).reshape(-1, 3)
    d = np.asarray(d, np.float32).reshape(-1, 3)
    prims = np.asarray(prims, np.float32)
    n_rays, n_prim = len(o), len(prims)
    packets = {"tri": triangle_packets, "par": parallelogram_packets, "sph": sphere_packets}[kind](prims)
    prog = device.program(kernels.source_from_text(PAIR_KERNELS), tuple(options))
    mf = cl.mem_flags
    ctx, q = device.ctx, device.queue
    pb = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=packets)
    ob, db = _ray_buffers(ctx, o, d, tmax)
    n = n_rays * n_prim
    out = np.empty((n, 4), np.float32)
    anyh = np.empty(n, np.int32)
    outb = cl.Buffer(ctx, mf.WRITE_ONLY, out.nbytes)
    anyb = cl.Buffer(ctx, mf.WRITE_ONLY, anyh.nbytes)
    gs, ls = (device.global_size(n),), (device.local_size,)
    if kind != "sph":
        raw = np.empty((n, 4), np.float32)
        rawb = cl.Buffer(ctx, mf.WRITE_ONLY, raw.nbytes)
        cl.Kernel(prog, f"{kind}_pairs")(q, gs, ls, pb, np.int32(n_prim), ob, db, np.int32(n_rays), outb, anyb, rawb)
        cl.enqueue_copy(q, raw, rawb)
    else:
        cl.Kernel(prog, "sph_pairs")(q, gs, ls, pb, np.int32(n_prim), ob, db, np.int32(n_rays), outb, anyb)
    cl.enqueue_copy(q, out, outb)
    cl.enqueue_copy(q, anyh, anyb)
    shape = (n_rays, n_prim)
    res = {"t": out[:, 0].reshape(shape), "prim": out[:, 3].copy().view(np.int32).reshape(shape), "any": anyh.reshape(shape).astype(bool)}
    if kind != "sph":
        res.update(u=out[:, 1].reshape(shape), v=out[:, 2].reshape(shape), raw=raw.reshape(shape + (4,)))
    return res


# ---- float64 references ---------------------------------------------------------------


def ref_triangles(o, d, tris):
    """Exact-ish (float64 on the float32 inputs) Möller–Trumbore for all (ray, triangle) pairs.
    Returns t (inf: miss), u, v, hit, margin (min barycentric, in barycentric units) and
    cos (|cos| of the incidence angle), each (n_rays, n_tris)."""
    O = np.asarray(o, np.float64)[:, None, :]
    D = np.asarray(d, np.float64)[:, None, :]
    T = np.asarray(tris, np.float32).astype(np.float64)
    v0, e1, e2 = T[None, :, 0], T[None, :, 1] - T[None, :, 0], T[None, :, 2] - T[None, :, 0]
    P = np.cross(D, e2)
    det = np.sum(e1 * P, -1)
    S = O - v0
    Q = np.cross(S, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        u = np.sum(S * P, -1) * inv
        v = np.sum(D * Q, -1) * inv
        t = np.sum(e2 * Q, -1) * inv
        n = np.cross(e1, e2)
        cos = np.abs(np.sum(n * D, -1)) / (np.linalg.norm(n, axis=-1) * np.linalg.norm(D, axis=-1))
    margin = np.minimum(np.minimum(u, v), 1.0 - u - v)
    ok = np.isfinite(t) & (det != 0)
    hit = ok & (margin >= 0) & (t > 0)
    return np.where(hit, t, np.inf), u, v, hit, np.where(ok, margin, -np.inf), np.nan_to_num(cos)


def ref_spheres(o, d, sph):
    """float64 ray–sphere for all pairs: t (inf: miss) of the first hit with t > 0 (far root
    when the origin is inside or on the surface), line distance to the centre over r, and
    |o - c| / r, each (n_rays, n_spheres)."""
    O = np.asarray(o, np.float64)[:, None, :]
    D = np.asarray(d, np.float64)[:, None, :]
    S = np.asarray(sph, np.float32).astype(np.float64)
    c, r = S[None, :, :3], np.abs(S[None, :, 3])
    f = O - c
    a = np.sum(D * D, -1)
    b = np.sum(f * D, -1)
    l = f - (b / a)[..., None] * D
    dist = np.linalg.norm(l, axis=-1)
    disc = a * (r * r - dist * dist)
    sq = np.sqrt(np.maximum(disc, 0))
    t0, t1 = (-b - sq) / a, (-b + sq) / a
    orad = np.linalg.norm(f, axis=-1) / r
    t = np.where(t0 > 0, t0, np.where(t1 > 0, t1, np.inf))
    return np.where(disc >= 0, t, np.inf), dist / r, orad


def closest_of(ts):
    """Index and t of the smallest entry per row of a (n_rays, n) array, and the runner-up t."""
    idx = np.argmin(ts, axis=1)
    best = ts[np.arange(len(ts)), idx]
    part = np.partition(ts, 1, axis=1)[:, 1] if ts.shape[1] > 1 else np.full(len(ts), np.inf)
    return idx, best, part


# ---- meshes ------------------------------------------------------------------------


def icosphere(subdivisions: int, radius: float = 1.0, center=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A closed, consistently wound icosphere as (n, 3, 3) float32 (shared vertices bit-identical)."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    v = (m.vertices + np.asarray(center)).astype(np.float32)
    return v[m.faces]


def bumpy_closed_mesh(subdivisions: int = 3, seed: int = 0) -> np.ndarray:
    """A closed icosphere with noisy radii (non-convex, sharp dihedral angles)."""
    import trimesh

    rng = np.random.default_rng(seed)
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = m.vertices * rng.uniform(0.7, 1.3, (len(m.vertices), 1))
    return v.astype(np.float32)[m.faces]


def random_unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def device():
    from worker.device import default_device

    return default_device()


__all__ = ["F32_EPS", "run_pairs", "ref_triangles", "ref_spheres", "closest_of", "icosphere", "bumpy_closed_mesh", "random_unit", "device"]
