"""The host ↔ device layout of kernels/layout/, checked against what the compilers see.

Every record is compiled (OpenCL through the program prelude every kernel gets, C
through the committed worker/bvh/bvh_layout.h) and its sizeof / offsetof compared with
the Python declaration; a record whose fields are listed out of their declared order
fails that comparison, and so does the C header. No .cl file restates a generated
``#define``, the header is fresh, the compiled BVH builder agrees, and the contract
holds no device codes.
"""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
from pathlib import Path
from typing import get_args

import numpy as np
import pytest

import kernels
from kernels import layout
from kernels.layout import bvh, kernel_args, lanes, lights, materials
from kernels.layout.records import Field, LayoutError, Record

ROOT = Path(__file__).resolve().parents[1]


def _probe_source(records: list[Record], extra_structs: str = "") -> tuple[str, list[int]]:
    """A kernel writing sizeof and each field's offsetof of every record, and the declared values."""
    stores, expected = [], []
    for r in records:
        stores.append(f"out[{len(expected)}] = (int)sizeof({r.name});")
        expected.append(r.size)
        for f in r.fields:
            stores.append(f"out[{len(expected)}] = (int)__builtin_offsetof({r.name}, {f.name});")
            expected.append(f.offset)
    body = "\n    ".join(stores)
    return f"{extra_structs}\n__kernel void probe(__global int* out) {{\n    {body}\n}}\n", expected


def _device_values(device, source: str, n: int) -> list[int]:
    import pyopencl as cl

    prog = device.program(kernels.source_from_text(source))
    out = np.full(n, -1, np.int32)
    buf = cl.Buffer(device.ctx, cl.mem_flags.WRITE_ONLY, out.nbytes)
    cl.Kernel(prog, "probe")(device.queue, (1,), None, buf)
    cl.enqueue_copy(device.queue, out, buf)
    device.queue.finish()
    return out.tolist()


def _misordered(record: Record) -> Record:
    """The record with its first two fields swapped in the list, offsets unchanged, renamed."""
    f = list(record.fields)
    f[0], f[1] = f[1], f[0]
    return dataclasses.replace(record, name=f"Misordered{record.name}", fields=tuple(f))


def test_every_record_is_checked():
    names = {r.name for r in layout.records()}
    assert {"BvhNode", "MaterialRecord", "LightRecord", "AliasEntry", "PrimInfo", "SphereRecord", "TriUvRecord"} <= names


def test_opencl_structs_have_the_declared_sizes_and_offsets(device):
    source, expected = _probe_source(layout.records())
    assert _device_values(device, source, len(expected)) == expected


@pytest.mark.parametrize("record", [bvh.NODE, materials.MATERIAL, lights.LIGHT], ids=lambda r: r.name)
def test_a_wrong_field_order_fails_the_opencl_check(device, record):
    wrong = _misordered(record)
    source, expected = _probe_source([wrong], wrong.struct("opencl"))
    assert _device_values(device, source, len(expected)) != expected


def _c_compiles(header: str, tmp_path: Path) -> bool:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    (tmp_path / "bvh_layout.h").write_text(header)
    (tmp_path / "probe.c").write_text('#include "bvh_layout.h"\nint main(void) { return 0; }\n')
    run = subprocess.run([cc, "-std=c99", "-fsyntax-only", str(tmp_path / "probe.c")], capture_output=True, text=True)
    return run.returncode == 0


def test_c_header_is_fresh_and_compiles(tmp_path):
    header = (ROOT / layout.C_HEADER_PATH).read_text()
    assert header == layout.c_header(), "worker/bvh/bvh_layout.h is stale: run python -m kernels.layout"
    assert _c_compiles(header, tmp_path)  # its _Static_asserts hold


def test_a_wrong_field_order_fails_the_c_header(tmp_path, monkeypatch):
    monkeypatch.setattr(bvh, "FAMILY", (_misordered(bvh.NODE), *bvh.FAMILY[1:]))
    assert not _c_compiles(layout.c_header(), tmp_path)


def test_the_compiled_bvh_builder_agrees():
    from worker.bvh import _build

    assert _build.WIDE == bvh.WIDE
    assert _build.NODE_FLOATS == bvh.NODE.words
    assert _build.EMPTY_REF == bvh.CONSTANTS["BVH_EMPTY_REF"]
    assert (_build.TRI_ROWS, _build.PAR_ROWS, _build.SPH_ROWS) == tuple(len(r.rows) for r in (bvh.TRIANGLE, bvh.PARALLELOGRAM, bvh.SPHERE))


def test_the_traversal_row_trick_holds():
    # bvh_traverse.cl reads a hi row as lo row ^ 8
    for axis in "xyz":
        lo, hi = bvh.NODE.word(f"lo_{axis}"), bvh.NODE.word(f"hi_{axis}")
        assert hi == lo ^ 8 and lo % 16 == 0


def test_parallelograms_start_with_the_triangle_rows():
    # MOELLER_TRUMBORE_DEFINE reads both kinds of packet by the TRI_*_ROW rows
    assert [r.replace("p0", "v0") for r in bvh.PARALLELOGRAM.rows[:9]] == list(bvh.TRIANGLE.rows[:9])


def test_no_kernel_source_restates_a_generated_define():
    generated = set(re.findall(r"^#define (\w+)", layout.opencl_prelude(), re.M))
    copies = []
    for path in (ROOT / "kernels").rglob("*.cl"):
        for name in re.findall(r"^\s*#\s*define\s+(\w+)", path.read_text(), re.M):
            if name in generated:
                copies.append(f"{path.relative_to(ROOT)}: {name}")
    assert not copies


def test_numpy_dtypes_follow_the_declaration():
    for r in layout.records():
        dt = np.dtype(r.numpy_dtype())
        assert dt.itemsize == r.size
        assert [dt.fields[f.name][1] for f in r.fields] == [f.offset for f in r.fields]


def test_material_records_are_written_by_the_declaration():
    from service.scene.materials import Dielectric
    from worker.scene_compile import material_record

    rec = material_record(Dielectric(ior=1.7, tint=(0.1, 0.2, 0.3))).reshape(-1)
    m = materials.MATERIAL
    assert rec[m.word("type")] == materials.CODES["MAT_DIELECTRIC"]
    assert rec[m.word("p0")] == np.float32(1.7)
    assert rec[m.word("c0") : m.word("c0") + 3].tolist() == pytest.approx([0.1, 0.2, 0.3])


def test_every_contract_material_has_one_device_code():
    from service.scene.materials import Material

    types = {get_args(m.model_fields["type"].annotation)[0] for m in get_args(get_args(Material)[0])}
    # two_sided is a wrapper, no BSDF: its record is its bsdf's with MAT_FLAG_TWO_SIDED set
    assert types - {"two_sided"} == set(materials.MATERIAL_CODES)
    assert len(set(materials.MATERIAL_CODES.values())) == len(types) - 1


def test_the_contract_holds_no_device_codes():
    text = "\n".join(p.read_text() for p in (ROOT / "service" / "scene").rglob("*.py"))
    assert "MATERIAL_CODES" not in text and "FILTER_CODES" not in text and "kernels.layout" not in text
    assert "_CODES = " not in text, "a device code table in the contract: declare it in kernels/layout/"


def test_lane_table_rows_cover_the_records():
    rows = lanes.ROWS
    assert rows["LANE_TABLE_ROWS"] - rows["LT_MAT"] == 13  # type, flags, p0, p1, c0, c1, c2
    assert rows["LT_ALIAS_KEEP"] - rows["LT_LIGHT_TYPE"] == 20


def test_overlapping_fields_are_refused():
    with pytest.raises(LayoutError, match="overlap"):
        Record("Bad", "BAD", 8, (Field("a", "float", 0, 2), Field("b", "float", 4)))


def test_arguments_are_bound_by_name():
    names = kernel_args.GEOMETRY_PARAMS.names
    values = {n: i for i, n in enumerate(reversed(names))}
    assert kernel_args.GEOMETRY_PARAMS.bind(values) == [values[n] for n in names]
    with pytest.raises(KeyError, match="missing \\['root'\\]"):
        kernel_args.GEOMETRY_PARAMS.bind({n: 0 for n in names if n != "root"})
    with pytest.raises(KeyError, match="unknown \\['roots'\\]"):
        kernel_args.GEOMETRY_PARAMS.bind({**values, "roots": 0})


READ_BACK = r"""
#define LANES 1
#include "lights/light.cl"
// what the kernels read from the records the host wrote: 8 floats per light, 13 per material
__kernel void read_back(SCENE_DATA_PARAMS, __global float* lights_out, __global float* materials_out, __global float* env_out) {
    SceneData sd = scene_data(SCENE_DATA_PARAMS_ARGS);
    for (int i = 0; i < sd.n_lights; ++i) {
        const LightHead h = light_head(&sd, i);
        __global float* o = lights_out + 8 * i;
        o[0] = (float)h.type; o[1] = (float)h.index; o[2] = (float)h.flags; o[3] = h.pmf;
        o[4] = h.Le.x; o[5] = h.Le.y; o[6] = h.Le.z; o[7] = h.area;
    }
    for (int i = 0; i < sd.n_materials; ++i) {
        const Material m = scene_material(&sd, i);
        __global float* o = materials_out + 13 * i;
        o[0] = (float)m.type; o[1] = (float)m.flags; o[2] = m.p0; o[3] = m.p1;
        o[4] = m.c0.x; o[5] = m.c0.y; o[6] = m.c0.z; o[7] = m.c1.x; o[8] = m.c1.y; o[9] = m.c1.z;
        o[10] = m.c2.x; o[11] = m.c2.y; o[12] = m.c2.z;
    }
    const float3 env = environment_radiance(&sd);
    env_out[0] = env.x; env_out[1] = env.y; env_out[2] = env.z; env_out[3] = environment_pdf(&sd);
}
"""


def _record_scene():
    from service.scene import validate_scene
    from tests.scenes import scene

    return validate_scene(
        scene(
            [
                {
                    "type": "sphere",
                    "center": [0, 0, 0],
                    "radius": 0.4,
                    "material": {"type": "dielectric", "ior": 1.33, "tint": [0.9, 0.8, 0.7]},
                },
                {
                    "type": "sphere",
                    "center": [1, 0, 0],
                    "radius": 0.3,
                    "material": {"type": "blinn_phong", "kd": [0.5, 0.2, 0.1], "ks": 0.3},
                },
                {"type": "sphere", "center": [0, 1, 0], "radius": 0.2, "material": {"type": "conductor", "tint": [0.5, 0.6, 0.7]}},
                {"type": "sphere", "center": [0, 0, 1], "radius": 0.25, "emission": [3, 2, 1], "material": {"type": "mirror"}},
                {"type": "rectangle", "emission": [6, 5, 4], "emission_two_sided": True, "transform": [{"translate": [0, 2, 0]}]},
                # the microfacet types, which also use c1, c2 and p1
                {
                    "type": "sphere",
                    "center": [2, 0, 0],
                    "radius": 0.2,
                    "material": {"type": "rough_conductor", "alpha_u": 0.1, "alpha_v": 0.3},
                },
                {
                    "type": "sphere",
                    "center": [3, 0, 0],
                    "radius": 0.2,
                    "material": {"type": "rough_dielectric", "ior": 1.4, "roughness": 0.5},
                },
                {"type": "sphere", "center": [4, 0, 0], "radius": 0.2, "material": {"type": "thin_dielectric", "ior": 1.6}},
                {"type": "sphere", "center": [5, 0, 0], "radius": 0.2, "material": {"type": "rough_plastic", "diffuse_reflectance": 0.3}},
                {"type": "sphere", "center": [6, 0, 0], "radius": 0.2, "material": {"type": "gltf_pbr", "metallic": 0.3, "roughness": 0.6}},
                {
                    "type": "sphere",
                    "center": [7, 0, 0],
                    "radius": 0.2,
                    "material": {"type": "phong", "ks": 0.3, "ambient": [0.1, 0.2, 0.3]},
                },
                {
                    "type": "sphere",
                    "center": [8, 0, 0],
                    "radius": 0.2,
                    "material": {"type": "plastic", "diffuse_reflectance": [0.6, 0.3, 0.2], "nonlinear": True},
                },
            ],
            lights=[
                {"type": "point", "position": [1, 1, 2], "intensity": 2.0},
                {"type": "spot", "position": [1, 2, 2], "target": [0, 0, 0], "intensity": 3.0},
                {"type": "directional", "direction": [0, -1, 0.2], "irradiance": 1.5},
                {"type": "environment", "radiance": 0.05},
            ],
        )
    )


def _read_back(device, tables: bool, light_dtype: np.dtype):
    """(what the kernels read, what the host wrote by light_dtype) of _record_scene's lights,
    materials and environment."""
    import pyopencl as cl

    from worker.scene_compile import compile_scene
    from worker.scene_device import SceneBuffers

    cs = compile_scene(_record_scene())
    sb = SceneBuffers(device, cs)
    prog = device.program(kernels.source_from_text(READ_BACK, "" if tables else "#define SCENE_NO_LANE_TABLES 1\n"))
    n_l, n_m = cs.n_lights, len(cs.materials)
    outs = [np.zeros(8 * n_l, np.float32), np.zeros(13 * n_m, np.float32), np.zeros(4, np.float32)]
    bufs = [cl.Buffer(device.ctx, cl.mem_flags.WRITE_ONLY, o.nbytes) for o in outs]
    cl.Kernel(prog, "read_back")(device.queue, (1,), None, *sb.kernel_args, *bufs)
    for o, b in zip(outs, bufs, strict=True):
        cl.enqueue_copy(device.queue, o, b)
    device.queue.finish()
    lt = cs.lights.reshape(n_l, -1).view(light_dtype)[:, 0]
    want_l = np.column_stack([lt["type"], lt["index"], lt["flags"], lt["pmf"], lt["le"], lt["area"]])
    mt = cs.materials.reshape(n_m, -1).view(np.dtype(materials.MATERIAL.numpy_dtype()))[:, 0]
    want_m = np.column_stack([mt["type"], mt["flags"], mt["p0"], mt["p1"], mt["c0"], mt["c1"], mt["c2"]])
    # the readers skip c1 / c2 of types that have none (kept 0); the microfacet types have them
    wide = mt["type"] >= materials.CODES["MAT_ROUGH_CONDUCTOR"]
    no_c12 = ~np.isin(mt["type"], [materials.CODES["MAT_BLINN_PHONG"], materials.CODES["MAT_CONDUCTOR"]]) & ~wide
    want_m[no_c12, 7:] = 0.0
    rough = np.isin(mt["type"], [materials.CODES[f"MAT_ROUGH_{t}"] for t in ("CONDUCTOR", "DIELECTRIC", "PLASTIC")])
    assert rough.sum() == 3 and want_m[rough, 10:12].all()  # their c2: scale, alphas, alphas (and F_dr)
    assert n_l == 7 and set(lt["type"].astype(int)) == set(lights.TYPES.values.values())
    assert set(mt["type"].astype(int)) == set(materials.MATERIAL_CODES.values())
    env = lt[lt["type"] == lights.TYPES["LIGHT_ENVIRONMENT"]][0]
    got = (outs[0].reshape(n_l, 8), outs[1].reshape(n_m, 13), outs[2])
    want = (want_l, want_m, np.array([*env["le"], env["pmf"] / (4 * np.pi)], np.float32))
    return got, want


@pytest.mark.parametrize("tables", [True, False], ids=["lane tables", "records"])
def test_kernels_read_back_what_the_host_wrote(device, tables):
    """The host packs lights and materials by the declaration; the kernels' readers
    (light_head, scene_material, environment_*) must see the same fields, from the
    records and from the lane tables."""
    got, want = _read_back(device, tables, np.dtype(lights.LIGHT.numpy_dtype()))
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
    np.testing.assert_allclose(got[2], want[2], rtol=1e-6)


def test_a_wrong_field_order_fails_the_read_back(device, monkeypatch):
    """Flags and pmf swapped in the declaration (offsets and all, so every struct check
    holds): the host writes by it, the kernels' record readers do not, and it shows."""
    import worker.scene_compile as scene_compile

    swapped = {"flags": 12, "pmf": 8}
    wrong = dataclasses.replace(
        lights.LIGHT, fields=tuple(dataclasses.replace(f, offset=swapped.get(f.name, f.offset)) for f in lights.LIGHT.fields)
    )
    monkeypatch.setattr(scene_compile, "LIGHT_DTYPE", np.dtype(wrong.numpy_dtype()))
    got, want = _read_back(device, False, np.dtype(wrong.numpy_dtype()))
    assert not np.array_equal(got[0], want[0])
