"""The volume helpers of kernels/volumes/ on the device, against numpy and scipy.

* vol_ln, ln(1 − a), exp and 1 − e^z (the inline replacements of PoCL's
  library calls) to a few float ulps over their ranges;
* opacity_correct = 1 − (1 − a)^r, relative error small even for tiny opacities;
* trilinear clamp-to-edge sampling = scipy.ndimage.map_coordinates(order=1, mode="nearest");
* the central-difference gradient and the transfer table lookup = np.interp.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import map_coordinates

import kernels

SRC = """
#include "volumes/grid_trilinear.cl"
#include "volumes/transfer_function.cl"

__kernel void scalar_fns(__global const float* x, __global const float* y, __global float4* out, int n) {
    int i = get_global_id(0);
    if (i >= n) return;
    out[i] = (float4)(vol_ln(x[i]), vol_ln_1m(y[i]), vol_exp(-x[i]), vol_one_minus_exp(-x[i]));
}

__kernel void opacity(__global const float* a, __global const float* r, __global float* out, int n) {
    int i = get_global_id(0);
    if (i >= n) return;
    out[i] = opacity_correct(a[i], r[i]);
}

__kernel void sample_grid(__global const float* data, int4 dims, __global const float4* p,
                          __global float4* out, int n) {
    int i = get_global_id(0);
    if (i >= n) return;
    VolumeGrid g = grid_make(data, dims);
    float3 q = p[i].xyz;
    out[i] = (float4)(grid_trilinear(&g, q), grid_gradient(&g, q));
}

__kernel void lookup(__global const float4* table, int tn, float d0, float scale,
                     __global const float* d, __global float4* out, int n) {
    int i = get_global_id(0);
    if (i >= n) return;
    TransferTable tf;
    tf.table = table; tf.n = tn; tf.d0 = d0; tf.scale = scale;
    out[i] = transfer_lookup(&tf, d[i]);
}
"""


@pytest.fixture(scope="module")
def prog(device):
    import pyopencl as cl

    program = device.program(kernels.source_from_text(SRC), ("-cl-mad-enable",))
    return program, cl


class Buf:
    """An array to pass as a __global buffer (other arguments pass by value)."""

    def __init__(self, a):
        self.a = np.ascontiguousarray(a)


def _run(device, prog, name, n, *args, out_shape):
    program, cl = prog
    mf = cl.mem_flags
    vals = [cl.Buffer(device.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a.a) if isinstance(a, Buf) else a for a in args]
    out = np.empty(out_shape, np.float32)
    ob = cl.Buffer(device.ctx, mf.WRITE_ONLY, out.nbytes)
    k = cl.Kernel(program, name)
    k(device.queue, (device.global_size(n),), (device.local_size,), *vals, ob, np.int32(n))
    cl.enqueue_copy(device.queue, out, ob, is_blocking=True)
    return out


def test_inline_ln_and_exp(device, prog):
    rng = np.random.default_rng(1)
    x = np.concatenate([np.exp(rng.uniform(np.log(1e-30), np.log(80.0), 20000)), [1.0, 0.5, 2.0, 1.4142135]]).astype(np.float32)
    y = np.concatenate([10 ** rng.uniform(-8, 0, 10000) * 0.9999999, rng.uniform(0, 1, 10000), [0.0, 0.29, 0.2899]])
    y = np.resize(y, x.shape).astype(np.float32)
    out = _run(device, prog, "scalar_fns", len(x), Buf(x), Buf(y), out_shape=(len(x), 4))
    x64, y64 = x.astype(np.float64), y.astype(np.float64)
    # ln: absolute error (ln crosses 0 at 1), exp: relative
    assert (np.abs(out[:, 0] - np.log(x64)) / np.maximum(1.0, np.abs(np.log(x64)))).max() < 3e-7
    rel = lambda got, want: np.abs(got - want) / np.maximum(np.abs(want), 1e-37)  # noqa: E731
    assert rel(out[:, 1], np.log1p(-y64)).max() < 1e-6
    ok = x64 < 87.0
    assert rel(out[ok, 2], np.exp(-x64[ok])).max() < 1e-6
    assert (out[~ok, 2] == 0.0).all()
    assert rel(out[:, 3], -np.expm1(-x64)).max() < 1e-6


def test_opacity_correction_is_one_minus_power(device, prog):
    rng = np.random.default_rng(2)
    a = np.concatenate([10 ** rng.uniform(-7, 0, 20000) * 0.999999, [0.0, 1.0, 0.5]]).astype(np.float32)
    r = np.resize(10 ** rng.uniform(-3, 2, 20000), a.shape).astype(np.float32)
    got = _run(device, prog, "opacity", len(a), Buf(a), Buf(r), out_shape=(len(a),))
    with np.errstate(divide="ignore"):
        want = -np.expm1(r.astype(np.float64) * np.log1p(-a.astype(np.float64)))
    want[a == 1.0] = 1.0
    assert (np.abs(got - want) / np.maximum(want, 1e-30))[a > 0].max() < 2e-6
    assert got[a == 0].max() == 0.0 and got[a == 1].min() == 1.0


@pytest.mark.parametrize("shape", [(5, 7, 9), (1, 4, 3), (2, 1, 1)])
def test_trilinear_and_gradient_match_scipy(device, prog, shape):
    rng = np.random.default_rng(sum(shape))
    grid = rng.uniform(-1, 1, shape).astype(np.float32)  # [z, y, x]
    nz, ny, nx = shape
    n = 4000
    p = np.zeros((n, 4), np.float32)
    p[:, :3] = rng.uniform(-1.5, 1.5, (n, 3)) * [nx, ny, nz] * 0.6 + [nx / 2, ny / 2, nz / 2]
    p[:10, :3] = [
        [0, 0, 0],
        [nx - 1, ny - 1, nz - 1],
        [-3, -3, -3],
        [nx + 3, 0, 0],
        [0.5, 0.5, 0.5],
        [nx - 1.5, 0, 0],
        [1, 2, 3],
        [-0.5, -0.5, -0.5],
        [nx - 0.5, ny - 0.5, nz - 0.5],
        [2.25, 0.75, 1.5],
    ]
    out = _run(device, prog, "sample_grid", n, Buf(grid), np.array([nx, ny, nz, 0], np.int32), Buf(p), out_shape=(n, 4))

    def f(q):
        return map_coordinates(grid.astype(np.float64), [q[:, 2], q[:, 1], q[:, 0]], order=1, mode="nearest")

    q = p[:, :3].astype(np.float64)
    np.testing.assert_allclose(out[:, 0], f(q), atol=2e-6)
    for k, e in enumerate(np.eye(3)):
        np.testing.assert_allclose(out[:, 1 + k], (f(q + e) - f(q - e)) / 2, atol=4e-6)


def test_transfer_lookup_interpolates_the_table(device, prog):
    rng = np.random.default_rng(4)
    tn, d0, d1 = 1025, -0.3, 2.2
    table = rng.uniform(0, 1, (tn, 4)).astype(np.float32)
    nodes = np.linspace(d0, d1, tn)
    d = np.concatenate([rng.uniform(d0 - 1, d1 + 1, 5000), nodes[:50], [d0, d1]]).astype(np.float32)
    out = _run(
        device,
        prog,
        "lookup",
        len(d),
        Buf(table),
        np.int32(tn),
        np.float32(d0),
        np.float32((tn - 1) / (d1 - d0)),
        Buf(d),
        out_shape=(len(d), 4),
    )
    for c in range(4):
        # float32 positions in a 1025-entry table: ~1e-4 of an entry, times jumps of up to 1 here
        np.testing.assert_allclose(out[:, c], np.interp(d.astype(np.float64), nodes, table[:, c]), atol=2e-4)
