"""The path tracer's SIMD machinery: packet ray queries, lane tables, lane-generic code.

* The packet traversal (kernels/integrators/packet_trace.cl) finds the same closest
  hits and the same occlusion as the geometry core's per-ray traversal, on random
  triangles + spheres and on the Cornell box, for rays in every lane pattern.
* Rendering with the packet traversal forced on or off, with the lane tables off
  (the gather paths), without the AVX-512 builtins (the portable fallbacks) or with
  8 lanes instead of 16 gives the same image: the random numbers of a sample do not
  depend on any of them, only float rounding may.
* The 16-lane instance of the warps, the BSDFs and the light sampler returns what
  the scalar instance (the one the chi-square tests check) returns for the same inputs.
* The alias table reproduces the light selection pmf.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from geometry_kernels import ray_records

import kernels
from service.imaging.assemble import FilmAccumulator
from service.scene import validate_scene
from service.scene.materials import BlinnPhong, Conductor, Dielectric, Diffuse, Mirror
from service.scene.tiles import tile_grid
from tests.scenes import camera, scene
from worker.assets import AssetSource
from worker.geometry import GeometryBuffers, RayQueries
from worker.integrators.path import PathTracer, default_lanes
from worker.render import SceneRenderer
from worker.scene_compile import alias_table, compile_scene, material_record

ROOT = Path(__file__).resolve().parents[1]

PACKET_KERNELS = r"""
#define LANES 16
#include "integrators/packet_trace.cl"

inline void load_rays(__global const float4* org, __global const float4* dir, int n, int base, __global const int* mask,
                      lv3* o, lv3* d, lf* tmax, li* active) {
    lf_lanes ox, oy, oz, dx, dy, dz, tm;
    li_lanes act;
    for (int l = 0; l < LANES; ++l) {
        const int i = min(base + l, n - 1);
        const float4 a = org[i], b = dir[i];
        ox.a[l] = a.x; oy.a[l] = a.y; oz.a[l] = a.z; tm.a[l] = a.w;
        dx.a[l] = b.x; dy.a[l] = b.y; dz.a[l] = b.z;
        act.a[l] = (base + l < n && mask[i]) ? -1 : 0;
    }
    *o = v3(ox.v, oy.v, oz.v);
    *d = v3(dx.v, dy.v, dz.v);
    *tmax = tm.v;
    *active = act.v;
}

__kernel void packet_closest_k(GEOMETRY_PARAMS, int mode, __global const float4* org, __global const float4* dir,
                               __global const int* mask, int n, __global float4* out) {
    const int base = get_global_id(0) * LANES;
    if (base >= n) return;
    const SceneGeometry g = scene_geometry(GEOMETRY_PARAMS_ARGS);
    lv3 o, d;
    lf tmax, t, u, v;
    li active, prim;
    load_rays(org, dir, n, base, mask, &o, &d, &tmax, &active);
    li_lanes H, P;
    lf_lanes T, U, V;
    H.v = packet_closest(&g, mode, o, d, tmax, LF(0.0f), active, &t, &u, &v, &prim);
    T.v = t; U.v = u; V.v = v; P.v = prim;
    for (int l = 0; l < LANES; ++l)
        if (base + l < n)
            out[base + l] = H.a[l] ? (float4)(T.a[l], U.a[l], V.a[l], as_float(P.a[l]))
                                   : (float4)(-1.0f, 0.0f, 0.0f, as_float(BVH_EMPTY_REF));
}

__kernel void packet_occluded_k(GEOMETRY_PARAMS, int mode, __global const float4* org, __global const float4* dir,
                                __global const int* mask, int n, __global int* out) {
    const int base = get_global_id(0) * LANES;
    if (base >= n) return;
    const SceneGeometry g = scene_geometry(GEOMETRY_PARAMS_ARGS);
    lv3 o, d;
    lf tmax;
    li active;
    load_rays(org, dir, n, base, mask, &o, &d, &tmax, &active);
    li_lanes H;
    H.v = packet_occluded(&g, mode, o, d, tmax, LF(0.0f), active);
    for (int l = 0; l < LANES; ++l)
        if (base + l < n) out[base + l] = H.a[l] ? 1 : 0;
}
"""


@pytest.fixture(scope="module")
def packet_programs(device):
    # a 2-entry stack overflows on every query that meets a node with 3+ children entered
    return {
        stack: device.program(kernels.source_from_text(PACKET_KERNELS, f"#define PT_STACK {stack}\n" if stack else ""), ("-cl-mad-enable",))
        for stack in (0, 2)
    }


def _buf(device, a):
    import pyopencl as cl

    return cl.Buffer(device.ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))


def packet_queries(device, program, geo, o, d, tmax, mask, mode):
    import pyopencl as cl

    n = len(o)
    org, dirs = ray_records(o, d, tmax)
    args = [
        *geo.upload(device).kernel_args,
        np.int32(mode),
        _buf(device, org),
        _buf(device, dirs),
        _buf(device, mask.astype(np.int32)),
        np.int32(n),
    ]
    gsize = device.global_size(-(-n // 16))
    out_c = cl.Buffer(device.ctx, cl.mem_flags.WRITE_ONLY, 16 * n)
    out_o = cl.Buffer(device.ctx, cl.mem_flags.WRITE_ONLY, 4 * n)
    cl.Kernel(program, "packet_closest_k")(device.queue, (gsize,), (device.local_size,), *args, out_c)
    cl.Kernel(program, "packet_occluded_k")(device.queue, (gsize,), (device.local_size,), *args, out_o)
    c = np.empty((n, 4), np.float32)
    occ = np.empty(n, np.int32)
    cl.enqueue_copy(device.queue, c, out_c)
    cl.enqueue_copy(device.queue, occ, out_o)
    return c[:, 0], c[:, 3].view(np.int32), occ.astype(bool)


def cornell_triangles():
    d = json.loads((ROOT / "examples" / "cornell-box.json").read_text())
    cs = compile_scene(validate_scene(d))
    return cs.triangles, cs.spheres


def random_scene(rng):
    c = rng.uniform(-4, 4, (800, 1, 3))
    tris = (c + rng.normal(scale=0.4, size=(800, 3, 3))).astype(np.float32)
    sph = np.concatenate([rng.uniform(-4, 4, (60, 3)), rng.uniform(0.05, 0.6, (60, 1))], 1).astype(np.float32)
    return tris, sph


@pytest.mark.parametrize("which", ["cornell", "random"])
@pytest.mark.parametrize("mode,stack", [(1, 0), (0, 0), (1, 2)], ids=["packets", "per-lane", "stack-overflow"])
def test_packet_queries_match_the_core(device, packet_programs, which, mode, stack):
    packet_program = packet_programs[stack]
    rng = np.random.default_rng(5)
    tris, sph = cornell_triangles() if which == "cornell" else random_scene(rng)
    geo = GeometryBuffers.build(tris, sph)
    n = 16 * 700
    scale = 0.95 if which == "cornell" else 6.0
    o = rng.uniform(-scale, scale, (n, 3)).astype(np.float32)
    d = rng.normal(size=(n, 3)).astype(np.float32)
    tmax = np.where(rng.uniform(size=n) < 0.5, 3.0e38, rng.uniform(0.1, 3.0, n)).astype(np.float32)
    mask = rng.uniform(size=n) < 0.7  # inactive lanes in every pattern
    t, prim, occ = packet_queries(device, packet_program, geo, o, d, tmax, mask, mode)
    ref_t, _, _, ref_prim = RayQueries(device, geo).closest(o, d, tmax)
    ref_occ = RayQueries(device, geo).occluded(o, d, tmax)
    act = mask
    assert (occ[~act] == 0).all() and (t[~act] == -1).all()
    np.testing.assert_array_equal(occ[act], ref_occ[act])
    hit = act & (ref_t >= 0)
    np.testing.assert_array_equal(t[act] >= 0, ref_t[act] >= 0)
    np.testing.assert_allclose(t[hit], ref_t[hit], rtol=1e-5)
    # the same primitive, but for ties (a ray through a shared edge may report either side)
    same = prim[hit] == ref_prim[hit]
    assert same.mean() > 0.998, same.mean()


# -- whole renders --------------------------------------------------------------------------


def render_with(sc, assets=None, **kw):
    r = SceneRenderer(sc, assets)
    if kw:
        r.integrator = PathTracer(r.device, sc, r.device_geometry.kernel_args, r.scene_buffers.kernel_args, r.compiled.camera, **kw)
    acc = FilmAccumulator(sc.film)
    for t in tile_grid(sc.film):
        acc.add(r.render_tile(t))
    return acc.image().rgba


def mixed_scene():
    """Every material, sphere and triangle emitters, a point light and an environment."""
    return validate_scene(
        scene(
            [
                {"type": "box", "min": [-1, -1, -1], "max": [1, -0.8, 1], "material": {"type": "diffuse", "reflectance": 0.7}},
                {"type": "sphere", "center": [-0.35, -0.4, 0.0], "radius": 0.4, "material": {"type": "dielectric", "ior": 1.5}},
                {
                    "type": "sphere",
                    "center": [0.45, -0.45, 0.2],
                    "radius": 0.35,
                    "material": {"type": "blinn_phong", "kd": [0.5, 0.2, 0.1], "ks": 0.3, "exponent": 40},
                },
                {"type": "sphere", "center": [0.6, 0.3, -0.5], "radius": 0.2, "material": {"type": "conductor"}},
                {"type": "sphere", "center": [-0.6, 0.4, -0.4], "radius": 0.15, "emission": [3, 3, 2]},
                {"type": "rectangle", "material": {"type": "mirror"}, "transform": [{"scale": 0.4}, {"translate": [0, 0, -1.2]}]},
                {"type": "rectangle", "emission": [6, 5, 4], "transform": [{"scale": 0.3}, {"rotate_x": 90}, {"translate": [0, 1, 0]}]},
            ],
            lights=[{"type": "point", "position": [1, 1, 2], "intensity": 2.0}, {"type": "environment", "radiance": 0.05}],
            cam=camera((0, 0.2, 3), (0, -0.2, 0), fov=45),
            width=40,
            height=32,
            spp=8,
            max_depth=6,
            rr_depth=3,
            tile_size=16,
        )
    )


def mesh_scene():
    d = json.loads((ROOT / "examples" / "mesh.json").read_text())
    d["integrator"]["spp"] = 2
    d["film"].update(width=48, height=36)
    return validate_scene(d), AssetSource(ROOT / "examples")


def assert_same_image(a, b):
    d = np.abs(a - b)[..., :3]
    rel = d / np.maximum(np.maximum(np.abs(a[..., :3]), np.abs(b[..., :3])), 1e-3)
    # float rounding may flip a discrete choice (a ray through an edge) of a rare sample
    assert d.mean() < 1e-4 * max(float(a[..., :3].mean()), 1e-3)
    assert (rel > 1e-3).mean() < 0.005
    np.testing.assert_allclose(a[..., 3], b[..., 3], atol=0.02)


VARIANTS = {
    "per-lane traversal": dict(packet_mode=False),
    "packet traversal": dict(packet_mode=True),
    "no lane tables": dict(prelude="#define SCENE_NO_LANE_TABLES 1"),
    "no AVX-512 builtins": dict(prelude="#undef __AVX512F__\n#undef __AVX512BW__"),
    # the lane count this CPU does not take by default (8 <-> 16)
    "other lane count": dict(lanes=24 - default_lanes()),
    "per-lane traversal, other lane count": dict(packet_mode=False, lanes=24 - default_lanes()),
}


@pytest.fixture(scope="module")
def mixed_reference():
    return render_with(mixed_scene())


@pytest.mark.parametrize("variant", list(VARIANTS), ids=list(VARIANTS))
def test_variants_render_the_same_image(mixed_reference, variant):
    assert_same_image(mixed_reference, render_with(mixed_scene(), **VARIANTS[variant]))


def test_large_scene_takes_the_per_lane_traversal_and_matches_packets():
    sc, assets = mesh_scene()
    r = SceneRenderer(sc, assets)
    assert r.integrator.packet_mode == 0  # thousands of triangles
    assert r.integrator.lanes == default_lanes()
    assert_same_image(render_with(sc, assets), render_with(sc, assets, packet_mode=True))


def test_small_scene_takes_the_packet_traversal():
    r = SceneRenderer(mixed_scene())
    assert r.integrator.packet_mode == 1 and r.integrator.lanes == default_lanes()


def test_many_lights_and_materials_take_the_gather_paths():
    """40 emitting quads, each with its own material: past the lane tables' 32 columns, so the
    kernel reads lights, the alias table and materials with gathers (the code that
    "no lane tables" above checks against the tables on a small scene)."""
    shapes = [
        {
            "type": "rectangle",
            "material": {"type": "diffuse", "reflectance": 0.8},
            "transform": [{"scale": 3}, {"rotate_x": -90}, {"translate": [0, -1, 0]}],
        }
    ]
    for i in range(40):
        x, z = (i % 8) * 0.25 - 0.9, (i // 8) * 0.25 - 0.6
        shapes.append(
            {
                "type": "rectangle",
                "emission": [1 + i % 3, 1.5, 2 - i % 2],
                "material": {"type": "diffuse", "reflectance": 0.1 + 0.02 * i},
                "transform": [{"scale": 0.08}, {"rotate_x": 90}, {"translate": [x, 0.5, z]}],
            }
        )
    sc = validate_scene(
        scene(shapes, cam=camera((0, 1.5, 2.5), (0, -0.5, 0), fov=50), width=32, height=24, spp=16, max_depth=4, tile_size=16)
    )
    cs = compile_scene(sc)
    assert cs.n_lights == 80 and len(cs.materials) > 32
    img = render_with(sc)
    assert np.isfinite(img).all()
    # the floor under the emitters is lit (next-event estimation found them), the image is not noise
    floor = img[12:, :, :3].mean()
    assert floor > 0.05
    assert_same_image(img, render_with(sc, packet_mode=False))


def test_alias_table_reproduces_the_pmf():
    rng = np.random.default_rng(3)
    for pmf in [np.array([0.5, 0.5]), np.array([1.0]), np.array([0.0, 1.0, 0.0]), rng.random(37), rng.random(200) ** 4]:
        t = alias_table(pmf)
        n = len(pmf)
        keep, alias = t[:, 0].astype(np.float64), t[:, 1].view(np.int32)
        p = keep / n
        np.add.at(p, alias, (1.0 - keep) / n)
        np.testing.assert_allclose(p, pmf / pmf.sum(), atol=1e-6)


def test_alias_table_in_c_is_the_python_one_to_the_bit(monkeypatch):
    """The compiled loop (worker/bvh/_refit.c: alias_fill) gives the Python fallback's table bit for bit,
    so an image does not change with the extension: zeros among the weights, one huge weight, n = 1, n = 0,
    rounding leftovers (many equal weights) and an all-zero pmf."""
    import worker.scene_compile as compile_module

    compiled = compile_module._compiled_alias_fill
    assert compiled is not None, "worker/bvh/_refit.c was built without alias_fill"
    rng = np.random.default_rng(11)
    sparse = rng.random(5000)
    sparse[rng.random(5000) < 0.6] = 0.0
    huge = rng.random(3000)
    huge[1234] = 1e30
    pmfs = [rng.random(n) for n in (0, 1, 2, 3, 17, 1000)] + [sparse, huge, np.full(999, 0.1), np.zeros(7), rng.random(20_000) ** 8]
    for pmf in pmfs:
        monkeypatch.setattr(compile_module, "_compiled_alias_fill", None)
        python = alias_table(pmf)
        monkeypatch.setattr(compile_module, "_compiled_alias_fill", compiled)
        c = alias_table(pmf)
        assert c.tobytes() == python.tobytes(), len(pmf)
    with pytest.raises(TypeError, match="keep"):  # a buffer of another type is refused, not read past
        compiled(np.ones(4), np.ones(3), np.zeros(4, np.int32))


# -- the 16-lane instance of the lane-generic code against the scalar one -------------------

LANE_KERNEL = r"""
#include "lights/light.cl"

// per work item: LANES inputs; the scalar build has LANES == 1
__kernel void lanes_k(__global const float4* mat, float4 wo, float eta, __global const float4* u4,
                      __global float4* out, int n) {
    const int base = get_global_id(0) * LANES;
    if (base >= n) return;
    lf_lanes a, b, c, e;
    for (int l = 0; l < LANES; ++l) {
        const float4 u = u4[min(base + l, n - 1)];
        a.a[l] = u.x; b.a[l] = u.y; c.a[l] = u.z; e.a[l] = u.w;
    }
    const lv2 u = v2(a.v, b.v);
    const Material m = material_load(mat, LI(0));
    BsdfSample bs;
    const li ok = bsdf_sample(&m, v3_uni(wo.xyz), c.v, u, LF(eta), &bs);
    const lv3 f = bsdf_eval(&m, v3_uni(wo.xyz), square_to_cosine_hemisphere(u));
    const lf pdf = bsdf_pdf(&m, v3_uni(wo.xyz), square_to_uniform_sphere(u));
    const lv3 sph = square_to_uniform_sphere(u);
    const lv2 disk = square_to_disk(u);
    const lv3 cone = square_to_uniform_cone(u, LF(0.3f));
    const lv2 sc = sincos_2pi(e.v);
    lf_lanes r[20];
    const lf vals[20] = {ok ? LF(1.0f) : LF(0.0f), bs.wi.x, bs.wi.y, bs.wi.z, bs.weight.x, bs.weight.y, bs.weight.z,
                         bs.pdf, f.x, f.y, f.z, pdf, sph.x, sph.y, sph.z, disk.x, disk.y, cone.z, sc.x, sc.y};
    for (int k = 0; k < 20; ++k) r[k].v = vals[k];
    for (int l = 0; l < LANES; ++l)
        if (base + l < n)
            for (int k = 0; k < 5; ++k)
                out[(base + l) * 5 + k] = (float4)(r[4 * k].a[l], r[4 * k + 1].a[l], r[4 * k + 2].a[l], r[4 * k + 3].a[l]);
}
"""


@pytest.mark.parametrize(
    "material,theta,eta",
    [
        (Diffuse(reflectance=(0.8, 0.5, 0.2)), 30.0, 1.0),
        (BlinnPhong(kd=0.3, ks=0.6, exponent=30.0), 50.0, 1.0),
        (Mirror(reflectance=0.9), 20.0, 1.0),
        (Conductor(), 60.0, 1.0),
        (Dielectric(ior=1.5), 40.0, 1.5),
        (Dielectric(ior=1.5), 70.0, 1 / 1.5),
    ],
    ids=["diffuse", "blinn", "mirror", "conductor", "glass_in", "glass_out"],
)
def test_sixteen_lanes_compute_what_one_lane_does(device, material, theta, eta):
    import pyopencl as cl

    n = 16 * 64
    rng = np.random.default_rng(11)
    u = rng.random((n, 4)).astype(np.float32)
    t = np.radians(theta)
    wo = np.array([np.sin(t), 0.0, np.cos(t), 0.0], np.float32)
    mat = _buf(device, material_record(material).astype(np.float32))
    outs = []
    for lanes in (1, 16):
        prog = device.program(kernels.source_from_text(LANE_KERNEL, f"#define LANES {lanes}\n"))
        out = cl.Buffer(device.ctx, cl.mem_flags.WRITE_ONLY, 16 * 5 * n)
        cl.Kernel(prog, "lanes_k")(
            device.queue,
            (device.global_size(-(-n // lanes)),),
            (device.local_size,),
            mat,
            wo,
            np.float32(eta),
            _buf(device, u),
            out,
            np.int32(n),
        )
        res = np.empty((n, 20), np.float32)
        cl.enqueue_copy(device.queue, res, out)
        outs.append(res)
    np.testing.assert_allclose(outs[1], outs[0], rtol=2e-5, atol=2e-6)
