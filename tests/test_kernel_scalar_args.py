"""Scalar kernel arguments set by their bytes (worker/film.py, worker/device.py KernelLauncher).

pyopencl's `set_arg` costs a C++ exception per scalar, so the film's kernels are given their
argument types once (`set_scalar_arg_dtypes`) and `KernelLauncher` writes a launch's ints with
`_set_arg_buf`. A type list that drifts from its kernel's signature (an argument added to
kernels/film/splat.cl but not to the list) would shift every later argument: each list is
checked against the kernel's own argument count and its scalar positions against the kernel
source's, and the launcher's ints are read back from a kernel that copies them out.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

import kernels
from worker import film as film_mod
from worker.device import KernelLauncher, default_device

SPLAT_LISTS = {
    "splat_table": film_mod.SPLAT_TABLE_ARGS,
    "splat_resolve": film_mod.SPLAT_RESOLVE_ARGS,
    "filter_weights": film_mod.FILTER_WEIGHTS_ARGS,
    "splat_gather": film_mod.SPLAT_GATHER_ARGS,
}


def _signature(text: str, name: str) -> list[str]:
    """The parameter declarations of kernel `name` in `text`."""
    m = re.search(r"__kernel void " + name + r"\((.*?)\)\s*(//[^\n]*)?\s*\{", text, re.S)
    assert m, name
    params = re.sub(r"//[^\n]*", "", m.group(1))
    return [p.strip() for p in params.split(",")]


@pytest.mark.parametrize("name", sorted(SPLAT_LISTS))
def test_splat_argument_types_match_the_kernel(name):
    import pyopencl as cl

    device = default_device()
    program = device.program(kernels.source("film/splat.cl", "#define SPLAT_MARGIN 2\n#define SPLAT_FILTER 2\n"), ("-cl-mad-enable",))
    kernel = cl.Kernel(program, name)
    types = SPLAT_LISTS[name]
    assert kernel.num_args == len(types)
    decls = _signature(kernels.source("film/splat.cl"), name)
    expected = [np.int32 if d.startswith("int ") else np.float32 if d.startswith("float ") else None for d in decls]
    assert list(types) == expected


LAUNCH_KERNEL = r"""
__kernel void echo(__global const float* head, int a, int b, int c, float tail, __global int* out) {
    if (get_global_id(0) == 0) { out[0] = a; out[1] = b; out[2] = c; out[3] = (int)(tail + head[0]); }
}
"""


def test_launcher_ints_reach_the_kernel_on_every_launch():
    import pyopencl as cl

    device = default_device()
    kernel = cl.Kernel(device.program(LAUNCH_KERNEL), "echo")
    head = cl.Buffer(device.ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=np.array([2.0], np.float32))
    out = cl.Buffer(device.ctx, cl.mem_flags.READ_WRITE, 16)
    launcher = KernelLauncher(kernel, [head], 3, [np.float32(40.0)])
    for ints in ((1, -2, 3), (7, 1 << 30, -(1 << 31))):
        launcher.launch(device, 1, ints, [out])
        got = np.empty(4, np.int32)
        cl.enqueue_copy(device.queue, got, out)
        assert got.tolist() == [*ints, 42]
