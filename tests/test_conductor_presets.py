"""The named conductors: service/scene/conductor_presets.py against Mitsuba 3's own values.

tests/data/conductor-presets-mitsuba.json was written by
bench/mitsuba_conductor_presets.py from Mitsuba 3 itself (eta and k of its
``conductor`` plugin for each ``material``, and the plugin's reflectance at
several angles). Here: the module's (eta, k) equal Mitsuba's, and the device's
conductor Fresnel (kernels/bsdfs/fresnel.cl, the term the rough conductor uses)
with those values reproduces the reflectance Mitsuba computed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import kernels
from service.scene.conductor_presets import ALIASES, PRESETS, conductor_preset, names

TABLE = json.loads((Path(__file__).with_name("data") / "conductor-presets-mitsuba.json").read_text())

KERNEL = r"""
#include "bsdfs/fresnel.cl"
__kernel void fresnel_k(int n, __global const float4* cos_eta_k, __global float4* out) {
    int i = get_global_id(0);
    if (i >= n) return;
    float4 a = cos_eta_k[2 * i], b = cos_eta_k[2 * i + 1];
    out[i] = (float4)(fresnel_conductor(a.x, a.yzw, b.xyz), 0.0f);
}
"""


def test_presets_are_mitsubas_values():
    assert set(PRESETS) == set(TABLE["materials"])
    for name, rec in TABLE["materials"].items():
        eta, k = conductor_preset(name)
        np.testing.assert_allclose(eta, rec["eta"], rtol=1e-6, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(k, rec["k"], rtol=1e-6, atol=1e-9, err_msg=name)
    for metal in ("Au", "Ag", "Cu", "Al", "Cr", "Ni"):
        assert metal in names()
    assert conductor_preset("Ni") == PRESETS[ALIASES["Ni"]]


def test_unknown_preset_names_the_choices():
    with pytest.raises(KeyError, match="unknown conductor preset 'Unobtainium'.*Au"):
        conductor_preset("Unobtainium")


def test_device_fresnel_matches_mitsuba_reflectance(device):
    import pyopencl as cl
    import pyopencl.array as cla

    rows, expected = [], []
    for name in sorted(TABLE["materials"]):
        rec = TABLE["materials"][name]
        eta, k = conductor_preset(name)
        for angle, refl in zip(TABLE["angles_deg"], rec["reflectance"], strict=True):
            rows.append([np.cos(np.radians(angle)), *eta])
            rows.append([*k, 0.0])
            expected.append(refl)
    data = np.asarray(rows, np.float32)
    n = len(expected)
    buf = cla.to_device(device.queue, data.view(cl.cltypes.float4).ravel())
    out = cla.empty(device.queue, n, cl.cltypes.float4)
    prog = device.program(kernels.source_from_text(KERNEL))
    cl.Kernel(prog, "fresnel_k")(device.queue, (device.global_size(n),), (device.local_size,), np.int32(n), buf.data, out.data)
    o = out.get()
    got = np.stack([o["x"], o["y"], o["z"]], -1)
    np.testing.assert_allclose(got, np.asarray(expected), rtol=2e-4, atol=2e-5)
