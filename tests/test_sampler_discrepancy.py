"""The sampler of kernels/sampling/sobol_owen.cl.

Star discrepancy (D*_N over anchored boxes [0, v1) x [0, v2), pbrt-v4 §8.2.1) of
the first 2-D sample of a pixel, measured by brute force at N = 1024: the
Owen-scrambled Sobol' points must beat independent random points, by a wide
margin. Also: the sampler is a pure function of (seed, pixel, index, dim),
and values lie in [0, 1).
"""

from __future__ import annotations

import numpy as np
import pytest

import kernels

KERNEL = r"""
#include "sampling/sobol_owen.cl"
__kernel void points(uint seed, uint pixel, uint kind, uint dim, int n, __global float2* out) {
    int i = get_global_id(0);
    if (i >= n) return;
    Sampler s = sampler_start(seed, pixel, (uint)i, kind);
    s.dim = dim;
    out[i] = sampler_next_2d(&s);
}
"""


@pytest.fixture(scope="module")
def points(device):
    import pyopencl as cl
    import pyopencl.array as cla

    kernel = cl.Kernel(device.program(kernels.source_from_text(KERNEL)), "points")

    def run(n, seed=1, pixel=12345, kind=0, dim=0):
        out = cla.empty(device.queue, n, cl.cltypes.float2)
        kernel(
            device.queue,
            (device.global_size(n),),
            (device.local_size,),
            np.uint32(seed),
            np.uint32(pixel),
            np.uint32(kind),
            np.uint32(dim),
            np.int32(n),
            out.data,
        )
        a = out.get()
        return np.stack([a["x"], a["y"]], -1).astype(np.float64)

    return run


def star_discrepancy(p: np.ndarray) -> float:
    """Exact D*_N in 2-D by brute force over the critical boxes (corners at point coordinates and 1).

    For every box [0, a) x [0, b) with a, b taken from the point coordinates and 1,
    the count of points strictly inside (open box) and inside-or-on (closed box)
    is read from 2-D prefix sums over the coordinate ranks; the supremum of
    |count/N - a b| over both kinds is the star discrepancy.
    """
    n = len(p)
    xs = np.unique(np.concatenate([p[:, 0], [1.0]]))
    ys = np.unique(np.concatenate([p[:, 1], [1.0]]))
    ix = np.searchsorted(xs, p[:, 0])
    iy = np.searchsorted(ys, p[:, 1])
    grid = np.zeros((len(xs), len(ys)), np.int64)
    np.add.at(grid, (ix, iy), 1)
    closed = grid.cumsum(0).cumsum(1)  # points with x <= xs[i] and y <= ys[j]
    open_ = np.zeros_like(closed)  # points with x < xs[i] and y < ys[j]
    open_[1:, 1:] = closed[:-1, :-1]
    vol = xs[:, None] * ys[None, :]
    return float(max(np.max(closed / n - vol), np.max(vol - open_ / n)))


def test_star_discrepancy_brute_force_is_right():
    # One point at (0.5, 0.5): the worst box is [0,1) x [0,1) minus... D* = max(1 - 0.25, 0.25 ...) = 0.75.
    assert star_discrepancy(np.array([[0.5, 0.5]])) == pytest.approx(0.75)
    # A 2x2 centred grid: D* = 7/16 (box [0, 0.75]^2 holds all 4 points, volume 9/16).
    g = np.array([[0.25, 0.25], [0.25, 0.75], [0.75, 0.25], [0.75, 0.75]])
    assert star_discrepancy(g) == pytest.approx(7 / 16)


def test_sobol_discrepancy_beats_random(points):
    n = 1024
    sobol = [star_discrepancy(points(n, pixel=p, kind=0)) for p in range(8)]
    random = [star_discrepancy(points(n, pixel=p, kind=1)) for p in range(8)]
    # Random points: D* ~ 1/sqrt(N) ~ 0.03; (0,2)-sequences: O(log^2 N / N) ~ 0.003.
    assert max(sobol) < min(random), (sobol, random)
    assert np.mean(sobol) < 0.25 * np.mean(random), (np.mean(sobol), np.mean(random))
    assert max(sobol) < 0.01


def test_every_request_dimension_is_stratified(points):
    # Padded Sobol': later 2-D requests (a bounce's BSDF sample) are as uniform as the first.
    for dim in (2, 9, 37):
        assert star_discrepancy(points(1024, dim=dim)) < 0.01


def test_sampler_is_a_pure_function(points):
    a = points(4096, seed=5, pixel=77)
    b = points(4096, seed=5, pixel=77)
    np.testing.assert_array_equal(a, b)
    c = points(4096, seed=6, pixel=77)
    d = points(4096, seed=5, pixel=78)
    assert not np.array_equal(a, c) and not np.array_equal(a, d)
    # Prefixes agree: sample i does not depend on how many samples are drawn.
    np.testing.assert_array_equal(points(100, seed=5, pixel=77), a[:100])
    assert a.min() >= 0.0 and a.max() < 1.0
