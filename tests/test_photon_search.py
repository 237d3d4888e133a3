"""The photon gather's search (worker/photon_map.py, kernels/integrators/photon_gather.cl)
against a brute-force k-nearest search computed here.

The kernel's `photon_estimate` runs on query points among photons on two walls meeting
at a corner (plus photons of other orientations, and photons arriving from below the
surface); numpy finds, for each query, every photon within r_max whose normal is within
acos(0.9) of the query's, sorts them by distance, and forms the same estimate: the k-1
nearest over pi d_k^2 when k are found (the k-th left out), all of them over pi r_max^2
when fewer are. Dense and sparse regions exercise both cases, and every cell size.
"""

from __future__ import annotations

import numpy as np
import pytest

import kernels
from worker.device import default_device
from worker.photon_map import EMPTY, PHOTON_DTYPE, build_grid, cell_key

KERNEL = """
#include "integrators/photon_gather.cl"

__kernel void estimate_k(__global const float4* q_pos, __global const float4* q_n,
                         __global const float* pos, int stride, __global const float4* dir_power,
                         __global const int4* table, int reach, uint mask, float4 grid,
                         float r_max, int k, __global float4* out) {
    int i = get_global_id(0);
    Material m;
    m.type = MAT_DIFFUSE; m.flags = 0; m.p0 = 0.0f; m.p1 = 0.0f;
    m.c0 = (float3)(1.0f); m.c1 = (float3)(0.0f); m.c2 = (float3)(0.0f);
    float3 n = q_n[i].xyz, tt, tb;
    onb_from_normal(n, &tt, &tb);
    float3 L = photon_estimate(&m, q_pos[i].xyz, (float3)(0.0f, 0.0f, 1.0f), tt, tb, n, n, pos, stride, dir_power,
                               table, reach, mask, grid, r_max, k);
    out[i] = (float4)(L, 0.0f);
}
"""


def encode_unit_vector(n: np.ndarray) -> np.ndarray:
    """Octahedral 16+16-bit encoding, as kernels/core/math.cl's encode_unit_vector."""
    n = n.astype(np.float32)
    p = n[:, :2] / np.abs(n).sum(axis=1, keepdims=True)
    q = np.stack([1 - np.abs(p[:, 1]), 1 - np.abs(p[:, 0])], axis=1) * np.where(p >= 0, 1, -1)
    p = np.where(n[:, 2:3] < 0, q, p)
    u = (np.clip(p * 0.5 + 0.5, 0, 1) * 65535 + 0.5).astype(np.uint32)
    return u[:, 0] | (u[:, 1] << 16)


def decode_unit_vector(e: np.ndarray) -> np.ndarray:
    p = np.stack([e & 0xFFFF, e >> 16], axis=1).astype(np.float64) * (2 / 65535) - 1
    v = np.concatenate([p, 1 - np.abs(p).sum(axis=1, keepdims=True)], axis=1)
    t = np.maximum(-v[:, 2], 0)
    v[:, :2] += np.where(v[:, :2] >= 0, -t[:, None], t[:, None])
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def corner_photons(rng: np.random.Generator, n: int) -> np.ndarray:
    """Photons on the floor y = 0 and the wall z = 0 of [0, 1]^2, denser towards x = 0."""
    ph = np.zeros(n, PHOTON_DTYPE)
    floor = rng.random(n) < 0.6
    x = rng.random(n) ** 2
    a, b = rng.random(n), rng.random(n)
    ph["pos"] = np.where(floor[:, None], np.stack([x, 0 * a, b], 1), np.stack([x, a, 0 * b], 1))
    normal = np.where(floor[:, None], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
    # a few photons of a surface tilted away (not counted), and some arriving from below (no light)
    tilted = rng.random(n) < 0.1
    normal = np.where(tilted[:, None], [0.0, 0.6, 0.8], normal)
    ph["normal"] = encode_unit_vector(normal)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    up = np.where(floor[:, None], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
    below = rng.random(n) < 0.1
    d = np.where((np.sum(d * up, 1) < 0)[:, None] != below[:, None], -d, d)
    ph["dir"] = d
    ph["power"] = rng.random((n, 3)) * 1e-3
    return ph


def brute_force(ph: np.ndarray, q: np.ndarray, qn: np.ndarray, r_max: float, k: int) -> np.ndarray:
    pos = ph["pos"].astype(np.float64)
    normal = decode_unit_vector(ph["normal"])
    out = np.zeros((len(q), 3))
    for i in range(len(q)):
        d2 = ((pos - q[i]) ** 2).sum(axis=1)
        ok = (d2 < r_max * r_max) & (normal @ qn[i] >= 0.9)
        idx = np.flatnonzero(ok)
        idx = idx[np.argsort(d2[idx], kind="stable")][:k]
        if len(idx) == k and k > 1:
            r2, idx = d2[idx[-1]], idx[:-1]
        else:
            r2 = r_max * r_max
        lit = ph["dir"][idx].astype(np.float64) @ qn[i] > 1e-4
        out[i] = ph["power"][idx][lit].sum(axis=0) / np.pi / (np.pi * r2)
    return out


def build_estimate_kernel(*options: str):
    import pyopencl as cl

    device = default_device()
    return device, cl.Kernel(device.program(kernels.source_from_text(KERNEL), ("-cl-mad-enable", *options)), "estimate_k")


@pytest.fixture(scope="module")
def estimate_kernel():
    return build_estimate_kernel()


def gather(estimate_kernel, ph, q, qn, r_max, k, split):
    import pyopencl as cl

    device, kernel = estimate_kernel
    grid = build_grid(ph, r_max, split=split)
    mf = cl.mem_flags

    def buf(a):
        return cl.Buffer(device.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))

    four = lambda a: np.concatenate([a, np.zeros((len(a), 1))], axis=1).astype(np.float32)
    out = np.empty((len(q), 4), np.float32)
    out_buf = cl.Buffer(device.ctx, mf.WRITE_ONLY, out.nbytes)
    kernel(
        device.queue, (len(q),), None, buf(four(q)), buf(four(qn)), buf(grid.pos), np.int32(grid.pos.shape[1]),
        buf(grid.dir_power), buf(grid.table), np.int32(grid.reach),
        np.uint32(grid.mask), grid.grid_arg, np.float32(r_max), np.int32(k), out_buf,
    )  # fmt: skip
    cl.enqueue_copy(device.queue, out, out_buf)
    return out[:, :3].astype(np.float64)


@pytest.fixture(scope="module")
def corner_case():
    """Photons, queries and their brute-force estimates per (r_max, k), computed once."""
    rng = np.random.default_rng(5)
    ph = corner_photons(rng, 30_000)
    m = 200
    on_floor = rng.random(m) < 0.5
    u, v = rng.random(m), rng.random(m)
    q = np.where(on_floor[:, None], np.stack([u, 0 * v, v], 1), np.stack([u, v, 0 * v], 1))
    q[:20, 0] = rng.random(20) * 0.05  # at the corner's dense end
    for i in range(20, 40):  # on the corner line: photons of both walls within reach
        q[i, 2 if on_floor[i] else 1] = 0.0
    qn = np.where(on_floor[:, None], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
    return ph, q, qn, {(r_max, k): brute_force(ph, q, qn, r_max, k) for r_max, k in ((0.05, 16), (0.02, 50), (0.03, 1), (0.04, 64))}


@pytest.mark.parametrize("split", [0.5, 1.0, 2.0, 3.0])
def test_gather_finds_the_brute_force_nearest_photons(estimate_kernel, corner_case, split):
    ph, q, qn, reference = corner_case
    for (r_max, k), want in reference.items():
        got = gather(estimate_kernel, ph, q, qn, r_max, k, split)
        assert want.max() > 0
        np.testing.assert_allclose(got, want, rtol=2e-4, atol=1e-6 * want.max())


def floor_photons(pos: np.ndarray, power: np.ndarray) -> np.ndarray:
    ph = np.zeros(len(pos), PHOTON_DTYPE)
    ph["pos"] = pos
    ph["normal"] = encode_unit_vector(np.array([[0.0, 1.0, 0.0]]))[0]
    ph["dir"] = [0.0, 1.0, 0.0]
    ph["power"] = power
    return ph


def test_photons_at_one_distance_hand_the_search_to_the_heap(estimate_kernel):
    """The kernel ranks only the distance bin holding the k-th nearest; where that bin holds
    more candidates than it keeps (a crowd of 300 photons at one point, 0.01 from the
    query), the k nearest go to a heap, which the photons nearer than the crowd (in cells
    visited later) then replace. The crowd's photons are alike, so which of them a tie
    takes cannot change the sum."""
    rng = np.random.default_rng(7)
    queries = np.stack([0.3 + 0.4 * rng.random(12), np.zeros(12), 0.3 + 0.4 * rng.random(12)], axis=1)
    parts = [corner_photons(rng, 3_000)]
    for q in queries:
        parts.append(floor_photons(np.tile(q + [0.01, 0.0, 0.0], (300, 1)), [1e-3, 2e-3, 3e-3]))
        a, r = rng.random(40) * 2 * np.pi, 0.0099 * np.sqrt(rng.random(40))
        near = q + np.stack([r * np.cos(a), 0 * a, r * np.sin(a)], axis=1)
        parts.append(floor_photons(near, rng.random((40, 3)) * 1e-3))
    ph = np.concatenate(parts)
    qn = np.tile([0.0, 1.0, 0.0], (len(queries), 1))
    for k in (16, 64):
        want = brute_force(ph, queries, qn, 0.05, k)
        got = gather(estimate_kernel, ph, queries, qn, 0.05, k, 2.0)
        np.testing.assert_allclose(got, want, rtol=2e-4, atol=1e-6 * want.max())


def test_a_map_too_wide_for_the_cell_keys_gets_coarser_cells(estimate_kernel):
    """A cell's key packs 21 bits per axis: one photon 10^5 away from the others would
    need 10^7 cells of r_max / 2, so the grid takes coarser cells, and the search stays
    exact (also for a query whose neighbour cells lie outside the key's range)."""
    rng = np.random.default_rng(3)
    outlier = corner_photons(rng, 1)
    outlier["pos"] = [1e5, 0.0, 0.5]
    ph = np.concatenate([corner_photons(rng, 5_000), outlier])
    grid = build_grid(ph, 0.02, split=2.0)
    assert grid.split < 0.5 and grid.reach == 1
    cells = np.floor((grid.positions - grid.origin) * np.float32(grid.inv_cell))
    assert cells.max() < 2**21
    q = np.array([[0.1, 0.0, 0.5], [0.02, 0.0, 0.3], [0.5, 0.3, 0.0], [-grid.r_max / grid.split * 1.5, 0.0, 0.5]])
    qn = np.array([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    want = brute_force(ph, q, qn, 0.02, 16)
    assert want[:3].min() > 0
    np.testing.assert_allclose(gather(estimate_kernel, ph, q, qn, 0.02, 16, 2.0), want, rtol=2e-4, atol=1e-6 * want.max())


def test_the_generic_bsdf_sum_equals_the_diffuse_one(corner_case):
    """Diffuse surfaces sum the photons' powers once times albedo / pi; every other material
    evaluates its BSDF per photon. Built to take the latter on a diffuse surface, the kernel
    must find the same brute-force estimate."""
    ph, q, qn, reference = corner_case
    generic = build_estimate_kernel("-DPHOTON_GATHER_GENERIC_SUM")
    for (r_max, k), want in reference.items():
        np.testing.assert_allclose(gather(generic, ph, q, qn, r_max, k, 2.0), want, rtol=2e-4, atol=1e-6 * want.max())


def test_a_cell_split_beyond_the_kernels_tables_is_refused():
    ph = corner_photons(np.random.default_rng(2), 100)
    with pytest.raises(ValueError, match="split"):
        build_grid(ph, 0.05, split=9.0)


def test_every_photon_is_found_in_its_cell():
    rng = np.random.default_rng(1)
    ph = corner_photons(rng, 5_000)
    grid = build_grid(ph, 0.03)
    assert sorted(map(tuple, grid.positions.round(6))) == sorted(map(tuple, ph["pos"].astype(np.float32).round(6)))
    cells = np.floor((grid.positions - grid.origin) * np.float32(grid.inv_cell)).astype(np.int32)
    used = grid.table[grid.table[:, 0] != EMPTY]
    assert len(used) == len(grid.starts) - 1 <= (grid.mask + 1) // 2
    keys = cell_key(cells)
    for slot in used:
        start, end = slot[2], slot[3]
        assert end > start and np.all(keys[start:end] == slot[:2].view(np.uint64)[0])
    covered = np.sort(np.concatenate([np.arange(s, e) for s, e in used[:, 2:]]))
    np.testing.assert_array_equal(covered, np.arange(grid.count))
