"""The reconstruction filters of kernels/film/filters.cl, evaluated on the device.

Each filter integrates to the value service/scene/film.py documents (checked
against closed forms computed here independently), is zero at and past its
radius, and matches the filter Mitsuba's reference uses (the Gaussian's
evaluated samples in ../shared/reference/cornell-box.json).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, special

import kernels
from service.scene.film import BoxFilter, GaussianFilter, LanczosFilter, MitchellFilter, TentFilter
from worker.film import filter_params

KERNEL = r"""
#include "film/filters.cl"
__kernel void eval_filter(int type, float r, float p0, float p1, int n, __global const float* x, __global float* out) {
    int i = get_global_id(0);
    if (i < n) out[i] = filter1(type, r, p0, p1, x[i]);
}
// The eight-wide filter1 of film/splat.cl's weight rows (its own exp, filter_exp8), n a multiple of 8.
__kernel void eval_filter8(int type, float r, float p0, float p1, int n, __global const float* x, __global float* out) {
    int i = get_global_id(0);
    if (8 * i < n) vstore8(filter1(type, r, p0, p1, vload8(i, x)), i, out);
}
__kernel void eval_exp8(int n, __global const float* x, __global float* out) {
    int i = get_global_id(0);
    if (8 * i < n) vstore8(filter_exp8(vload8(i, x)), i, out);
}
"""

# A copy of ../shared/reference/cornell-box.json (Mitsuba 3's description of its Cornell box).
REFERENCE = Path(__file__).with_name("data") / "cornell-box-reference.json"


def _filter_runner(device, name: str, width: int):
    import pyopencl as cl
    import pyopencl.array as cla

    kernel = cl.Kernel(device.program(kernels.source_from_text(KERNEL)), name)

    def run(f, x):
        code, r, p0, p1 = filter_params(f)
        assert len(x) % width == 0
        xs = cla.to_device(device.queue, np.ascontiguousarray(x, np.float32))
        out = cla.empty_like(xs)
        kernel(
            device.queue,
            (device.global_size(len(x) // width),),
            (device.local_size,),
            np.int32(code),
            np.float32(r),
            np.float32(p0),
            np.float32(p1),
            np.int32(len(x)),
            xs.data,
            out.data,
        )
        return out.get().astype(np.float64)

    return run


@pytest.fixture(scope="module")
def eval_filter(device):
    return _filter_runner(device, "eval_filter", 1)


@pytest.fixture(scope="module")
def eval_filter8(device):
    return _filter_runner(device, "eval_filter8", 8)


def gaussian_integral_1d(sigma, r):
    return sigma * math.sqrt(2 * math.pi) * special.erf(r / (sigma * math.sqrt(2))) - 2 * r * math.exp(-r * r / (2 * sigma * sigma))


def lanczos_integral_1d(r):
    # sinc(x) sinc(x/r) has no closed-form integral: adaptive quadrature of the formula (numpy's sinc: sin(πt)/(πt))
    return integrate.quad(lambda x: np.sinc(x) * np.sinc(x / r), -r, r, limit=200, epsabs=1e-12)[0]


CASES = [
    (BoxFilter(radius=0.5), (2 * 0.5) ** 2),
    (BoxFilter(radius=1.5), (2 * 1.5) ** 2),
    (TentFilter(radius=1.0), 1.0**2),
    (TentFilter(radius=2.5), 2.5**2),
    (GaussianFilter(sigma=0.5, radius=2.0), gaussian_integral_1d(0.5, 2.0) ** 2),
    (GaussianFilter(sigma=1.0, radius=1.5), gaussian_integral_1d(1.0, 1.5) ** 2),
    (MitchellFilter(radius=2.0), (2.0 / 2) ** 2),
    (MitchellFilter(radius=3.0, b=0.0, c=0.5), (3.0 / 2) ** 2),
    *((LanczosFilter(radius=r), lanczos_integral_1d(r) ** 2) for r in (2.0, 3.0)),
]


@pytest.mark.parametrize("f,expected", CASES, ids=[f"{c[0].type}-r{c[0].radius}" for c in CASES])
def test_filter_integral_and_support(eval_filter, f, expected):
    r = f.radius
    # Midpoint rule on a fine grid over [-r, r): exact for box and tent up to the grid, O(h^2) otherwise.
    n = 200_000
    h = 2 * r / n
    x = -r + (np.arange(n) + 0.5) * h
    w = eval_filter(f, x)
    integral_2d = (w.sum() * h) ** 2  # separable
    assert integral_2d == pytest.approx(expected, rel=2e-4)
    outside = np.concatenate([np.linspace(r, r + 3, 1000), -np.linspace(r + 1e-4, r + 3, 1000)])
    assert np.all(eval_filter(f, outside) == 0.0), "filter is non-zero at or past its radius"


def test_gaussian_matches_mitsuba_reference(eval_filter):
    ref = json.loads(REFERENCE.read_text())["film"]["rfilter"]
    f = GaussianFilter(sigma=ref["stddev"], radius=ref["radius"])
    xs = np.array([float(k) for k in ref["eval_samples"]])
    expected = np.array(list(ref["eval_samples"].values()))
    # Mitsuba's table ends at x = r where our half-open support is already 0 (its value there is 2e-6).
    got = eval_filter(f, xs)
    np.testing.assert_allclose(got[:-1], expected[:-1], rtol=2e-3)
    assert got[-1] == 0.0 and expected[-1] < 1e-5


def test_mitchell_has_negative_lobes(eval_filter):
    w = eval_filter(MitchellFilter(radius=2.0), np.linspace(-2, 2, 4001))
    assert w.min() < 0.0 and w.max() == pytest.approx(8.0 / 9.0, rel=1e-4)  # M(0) = (6 - 2B)/6


def test_lanczos_is_mitsubas(eval_filter):
    """Mitsuba's lanczos (radius = lobes), its own eval where Mitsuba is installed, else its formula
    sin(πx)·sin(πx/r) / (πx·πx/r): the importer maps rfilter lanczos onto it (bench/scene_fuzz.py 6049)."""
    xs = np.array([0.0, 1e-5, 0.13, 0.5, 0.999, 1.0, 1.37, 2.2, 2.71, 2.999])
    for lobes in (2, 3):
        try:
            import mitsuba as mi

            mi.set_variant("scalar_rgb")
            mf = mi.load_dict({"type": "lanczos", "lobes": lobes})
            assert mf.radius() == pytest.approx(lobes)
            expected = np.array([mf.eval(float(x)) for x in xs])
        except ImportError:
            px = np.pi * xs
            with np.errstate(invalid="ignore", divide="ignore"):
                expected = np.where(xs < 1e-4, 1.0, np.sin(px) * np.sin(px / lobes) / (px * px / lobes))
        expected = np.where(xs < lobes, expected, 0.0)  # (Mitsuba's eval, and the film: zero past the radius)
        got = eval_filter(LanczosFilter(radius=float(lobes)), np.concatenate([xs, -xs]))
        np.testing.assert_allclose(got[: len(xs)], expected, atol=2e-6)
        np.testing.assert_allclose(got[len(xs) :], expected, atol=2e-6)  # even
    assert eval_filter(LanczosFilter(radius=3.0), np.array([1.5, 2.5])).tolist()[0] < 0.0  # its negative lobe


WIDE_CASES = [*(c[0] for c in CASES), GaussianFilter(sigma=0.1, radius=2.0), GaussianFilter(sigma=0.05, radius=3.0)]


@pytest.mark.parametrize("f", WIDE_CASES, ids=[f"{f.type}-r{f.radius}-{i}" for i, f in enumerate(WIDE_CASES)])
def test_eight_wide_filter_is_the_scalar_one_within_rounding(eval_filter, eval_filter8, f):
    # splat_table's weight rows (the float8 filter1, its inline exp) against the scalar filter1
    # of the gather path and of the tests above: the same weights up to float rounding.
    x = np.linspace(-f.radius - 1.0, f.radius + 1.0, 8 * 4001, dtype=np.float32)
    one, eight = eval_filter(f, x), eval_filter8(f, x)
    assert np.abs(eight - one).max() <= 4e-7 * max(1.0, np.abs(one).max())
    assert np.all(eight[(x < -f.radius) | (x >= f.radius)] == 0.0)


def test_inline_exp_is_within_two_ulp_and_zero_below_float_min(device):
    import pyopencl as cl
    import pyopencl.array as cla

    kernel = cl.Kernel(device.program(kernels.source_from_text(KERNEL)), "eval_exp8")
    x = np.concatenate([np.linspace(-87.0, 0.0, 8 * 50000), np.linspace(-200.0, -87.31, 8 * 100)]).astype(np.float32)
    xs = cla.to_device(device.queue, x)
    out = cla.empty_like(xs)
    kernel(device.queue, (device.global_size(len(x) // 8),), (device.local_size,), np.int32(len(x)), xs.data, out.data)
    got = out.get().astype(np.float64)
    ref = np.exp(x.astype(np.float64))
    inside = x >= -87.0
    ulp = np.spacing(ref[inside].astype(np.float32)).astype(np.float64)
    assert (np.abs(got[inside] - ref[inside]) / ulp).max() <= 2.0
    assert np.all(got[x < -87.3] == 0.0)
