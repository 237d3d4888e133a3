"""Chi-square tests of the warping routines in kernels/sampling/warp.cl, run on the device.

Each routine's samples are histogrammed and compared with the integral of its
own pdf over each cell; a wrong mapping or a pdf that disagrees with it fails.
Also checked: each pdf integrates to 1 over its domain.
"""

from __future__ import annotations

import numpy as np
import pytest

import kernels
from tests.chi2 import PlanarDomain, SphericalDomain, chi2_test

KERNEL = r"""
#include "sampling/warp.cl"
#include "sampling/sobol_owen.cl"

inline float4 warp(int which, float param, float2 u) {
    switch (which) {
        case 0: { float2 p = square_to_disk(u); return (float4)(p.x, p.y, 0.0f, 0.0f); }
        case 1: return (float4)(square_to_uniform_hemisphere(u), 0.0f);
        case 2: return (float4)(square_to_cosine_hemisphere(u), 0.0f);
        case 3: return (float4)(square_to_uniform_sphere(u), 0.0f);
        case 4: return (float4)(square_to_uniform_cone(u, param), 0.0f);
        case 5: return (float4)(square_to_blinn_phong_half(u, param), 0.0f);
    }
    return (float4)(0.0f);
}

inline float warp_pdf(int which, float param, float4 p) {
    switch (which) {
        case 0: return square_to_disk_pdf(p.xy);
        case 1: return square_to_uniform_hemisphere_pdf(p.xyz);
        case 2: return square_to_cosine_hemisphere_pdf(p.xyz);
        case 3: return INV_4PI_F;
        case 4: return square_to_uniform_cone_pdf(p.xyz, param);
        case 5: return square_to_blinn_phong_half_pdf(p.xyz, param);
    }
    return 0.0f;
}

__kernel void sample_warp(int which, float param, uint seed, int n, __global float4* out) {
    int i = get_global_id(0);
    if (i >= n) return;
    Sampler s = sampler_start(seed, (uint)i, 0u, 1u);
    out[i] = warp(which, param, sampler_next_2d(&s));
}

__kernel void pdf_warp(int which, float param, int n, __global const float4* pts, __global float* pdf) {
    int i = get_global_id(0);
    if (i >= n) return;
    pdf[i] = warp_pdf(which, param, pts[i]);
}
"""

N = 1_000_000


class WarpProgram:
    def __init__(self, program):
        import pyopencl as cl

        self.sample_warp = cl.Kernel(program, "sample_warp")
        self.pdf_warp = cl.Kernel(program, "pdf_warp")


@pytest.fixture(scope="module")
def warp_program(device):
    return WarpProgram(device.program(kernels.source_from_text(KERNEL)))


def run_samples(device, program, which, param, n=N, seed=7):
    import pyopencl as cl
    import pyopencl.array as cla

    out = cla.empty(device.queue, n, dtype=cl.cltypes.float4)
    program.sample_warp(
        device.queue,
        (device.global_size(n),),
        (device.local_size,),
        np.int32(which),
        np.float32(param),
        np.uint32(seed),
        np.int32(n),
        out.data,
    )
    a = out.get()
    return np.stack([a["x"], a["y"], a["z"]], axis=-1).astype(np.float64)


def run_pdf(device, program, which, param, points):
    import pyopencl as cl
    import pyopencl.array as cla

    pts = np.zeros(points.shape[:-1] + (4,), np.float32)
    pts[..., : points.shape[-1]] = points
    flat = pts.reshape(-1, 4)
    buf = cla.to_device(device.queue, flat.view(cl.cltypes.float4).ravel())
    pdf = cla.empty(device.queue, len(flat), np.float32)
    program.pdf_warp(
        device.queue,
        (device.global_size(len(flat)),),
        (device.local_size,),
        np.int32(which),
        np.float32(param),
        np.int32(len(flat)),
        buf.data,
        pdf.data,
    )
    return pdf.get().reshape(points.shape[:-1]).astype(np.float64)


CASES = [
    ("disk", 0, 0.0, PlanarDomain()),
    ("uniform_hemisphere", 1, 0.0, SphericalDomain()),
    ("cosine_hemisphere", 2, 0.0, SphericalDomain()),
    ("uniform_sphere", 3, 0.0, SphericalDomain()),
    ("uniform_cone", 4, 0.7, SphericalDomain()),
    ("blinn_phong_half_n20", 5, 20.0, SphericalDomain(res=(80, 40))),
]


@pytest.mark.parametrize("name,which,param,domain", CASES, ids=[c[0] for c in CASES])
def test_warp_chi2(device, warp_program, name, which, param, domain):
    samples = run_samples(device, warp_program, which, param)
    observed = domain.histogram(samples[:, :2] if which == 0 else samples)
    nodes, weights = domain.quadrature()
    pdf = run_pdf(device, warp_program, which, param, nodes)
    integral = (pdf * weights).sum(axis=-1)
    assert abs(integral.sum() - 1.0) < 2e-3, f"{name}: pdf integrates to {integral.sum():.5f}, not 1"
    result = chi2_test(observed, N * integral)
    assert result.passed, f"{name}: {result}"


def test_chi2_detects_a_wrong_pdf(device, warp_program):
    """The harness has power: cosine-hemisphere samples fail against the uniform-hemisphere pdf."""
    domain = SphericalDomain()
    samples = run_samples(device, warp_program, 2, 0.0, n=200_000)
    nodes, weights = domain.quadrature()
    wrong = (run_pdf(device, warp_program, 1, 0.0, nodes) * weights).sum(axis=-1)
    assert not chi2_test(domain.histogram(samples), 200_000 * wrong).passed
