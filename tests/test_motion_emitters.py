"""Emitters that move while the shutter is open (worker/light_motion.py, kernels/lights/light.cl: a moving light
sampled at the sample's time from the same segment words the BVH interpolates).

* A light sample at a random time lies on the emitter where it is then (float64 brute force over the
  piecewise-linear motion between the scene's own shapes at the time steps, not on the frame's emitter), its pdf
  is the area (disk, triangle) or cone (sphere) pdf of the emitter at that time, `light_pdf_at` at the point says
  the same, and its shadow ray through the scene's BVH at that time is not occluded by the emitter itself.
* A moving, growing emitting disk and sphere over a diffuse floor converge to the average of stills; light
  sampling alone (PATH_NEE_ONLY) and BSDF sampling alone (PATH_BSDF_ONLY) agree, and so does their MIS (the
  default); tiled == untiled.
* The light motion table holds the words of the BVH's segment records, bit for bit.
* A keyed point or spot light on a curved track converges to the average of stills; tiled == untiled.
* A still emitter with the shutter open (a moving shape beside it) renders the bits of the closed shutter.
"""

from __future__ import annotations

import numpy as np
import pytest

import kernels
from service.scene import validate_scene
from service.scene.timeline import scene_at, scene_at_time
from tests.image_blocks import blocks
from tests.motion_stills import FRAME, average_of_stills, block_error
from tests.test_motion_disks import q_axis
from worker.light_motion import PRIM_FLAG_MOVING, SPHERE_ROWS, SURFACE_ROWS
from worker.motion_blur import shutter_steps
from worker.render import SceneRenderer, render_frame
from worker.scene_compile import _disk_square


def over_a_floor(shape: dict, spp: int, shutter=(-0.5, 0.5), tile: int = 32, seed: int = 5, size: int = 32) -> dict:
    """Frames 1–3 of the emitter ``shape`` sliding 1.2 a frame along x and growing (scale 1 + 0.9 (f − 2)) above a
    diffuse floor, the scene's only light; the camera looks down at the floor's pool of light."""
    keys = [{"frame": f, "value": {"translate": [1.2 * (f - 2), 0, 0.7], "scale": 1 + 0.9 * (f - 2)}} for f in (1, 2, 3)]
    floor = {"type": "rectangle", "transform": [{"scale": 3}], "material": {"type": "diffuse", "reflectance": 0.8}}
    return {
        "camera": {"eye": [0, -2.2, 3.2], "target": [0, 0, 0.2], "fov": 48, "shutter": {"open": shutter[0], "close": shutter[1]}},
        "film": {"width": size, "height": size, "tile_size": tile, "filter": {"type": "box", "radius": 0.5}},
        "integrator": {"type": "path", "spp": spp, "max_depth": 2, "seed": seed},
        "shapes": [shape, floor],
        "animation": {"start": 1, "end": 3, "tracks": [{"target": "shapes[0].transform", "keys": keys}]},
    }


DARK = {"type": "diffuse", "reflectance": 0.0}
DISK = {"type": "disk", "radius": 0.4, "emission": [5, 5, 5], "flip_normals": True, "material": DARK}
SPHERE = {"type": "sphere", "radius": 0.25, "emission": [5, 5, 5], "material": DARK}
# a rectangle turning about an oblique axis as it slides: its normal and (chord) area change with the time
RECTANGLE = {"type": "rectangle", "emission": [5, 5, 5], "flip_normals": True, "material": DARK}


def turning(shape: dict) -> dict:
    """`over_a_floor` of ``shape`` turning 60° a frame about an oblique axis as it slides (size 0.3)."""
    d = over_a_floor(shape, 4)
    d["animation"]["tracks"][0]["keys"] = [
        {"frame": f, "value": {"translate": [1.2 * (f - 2), 0, 0.7], "rotate": q_axis(60 * (f - 2), (0.3, 0.8, 0.5)), "scale": 0.3}}
        for f in (1, 2, 3)
    ]
    return d


SAMPLE = r"""
#define LANES 1
#include "lights/light.cl"
#include "geometry/scene_intersect.cl"
// light samples from x (xyz, its time in w) with the numbers u (selection, then the 2d sample); out: the point
// (w: 1 where sampled), (pdf, occluded by the scene at the time, 0, 0)
__kernel void sample_at(GEOMETRY_PARAMS, SCENE_DATA_PARAMS, __global const float4* x, __global const float4* u, int n,
                        __global float4* out_p, __global float4* out_w) {
    const int i = get_global_id(0);
    if (i >= n) return;
    const SceneGeometry g = scene_geometry(GEOMETRY_PARAMS_ARGS);
    const SceneData sd = scene_data(SCENE_DATA_PARAMS_ARGS);
    LightSample ls;
    const float time = x[i].w;
    const int ok = light_sample(&sd, x[i].xyz, time, u[i].x, (float2)(u[i].y, u[i].z), &ls);
    float3 o, d;
    float tmax;
    light_shadow_ray(x[i].xyz, ls.wi, &ls, &o, &d, &tmax);
    const int occ = ok ? bvh_occluded_at(g.nodes, g.prims, g.root, o, d, tmax, time) : 0;
    out_p[i] = (float4)(x[i].xyz + ls.wi * ls.dist, ok ? 1.0f : 0.0f);
    out_w[i] = (float4)(ls.pdf, occ ? 1.0f : 0.0f, 0.0f, 0.0f);
}
// light_pdf_at of light `light` at p (xyz) with normal nrm from x (xyz, time in w)
__kernel void pdf_at(SCENE_DATA_PARAMS, __global const float4* x, __global const float4* p, __global const float4* nrm,
                     int light, int n, __global float* out) {
    const int i = get_global_id(0);
    if (i >= n) return;
    const SceneData sd = scene_data(SCENE_DATA_PARAMS_ARGS);
    out[i] = light_pdf_at(&sd, light, x[i].xyz, p[i].xyz, nrm[i].xyz, x[i].w);
}
"""


def _run(r: SceneRenderer, prelude: str, name: str, args: list, n: int, outs: list[np.ndarray]) -> None:
    import pyopencl as cl

    dev = r.device
    mf = cl.mem_flags
    options = tuple(r.scene_buffers.kernel_args.build_options) + tuple(r.device_geometry.kernel_args.build_options)
    prog = dev.program(kernels.source_from_text(SAMPLE, prelude), tuple(dict.fromkeys(options)))
    bufs = [
        cl.Buffer(dev.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a, np.float32)) if isinstance(a, np.ndarray) else a
        for a in args
    ]
    out_b = [cl.Buffer(dev.ctx, mf.WRITE_ONLY, o.nbytes) for o in outs]
    cl.Kernel(prog, name)(dev.queue, (dev.global_size(n),), (dev.local_size,), *bufs, np.int32(n), *out_b)
    for o, b in zip(outs, out_b, strict=True):
        cl.enqueue_copy(dev.queue, o, b)
    dev.queue.finish()


def surface_at(scene, i: int, u: np.ndarray, kind: str) -> tuple[np.ndarray, ...]:
    """Shape i at the fractions ``u`` of the shutter, float64, linear between the scene's own shapes at the time
    steps (what the BVH intersects): a rectangle's or disk's (c, a, b) (p = c + x a + y b), a sphere's (c, r)."""
    steps = shutter_steps(scene)
    assert steps is not None
    times = steps.times
    shapes = [scene_at_time(scene, FRAME - 0.5 + float(t)).shapes[i] for t in times]
    if kind == "sphere":
        geo = [np.array([*s.world_center_radius()[0], s.world_center_radius()[1]], np.float64) for s in shapes]
    elif kind == "disk":
        geo = [np.concatenate([np.asarray(v, np.float64) for v in _disk_square(s)[2]]) for s in shapes]
    else:
        geo = [np.concatenate([(m := s.matrix())[:3, 3], m[:3, 0], m[:3, 1]]) for s in shapes]
    g = np.stack(geo)
    j = np.clip(np.floor(u * (len(times) - 1)).astype(int), 0, len(times) - 2)
    f = (u - times[j]) / (times[j + 1] - times[j])
    at = g[j] + f[:, None] * (g[j + 1] - g[j])
    return (at[:, :3], at[:, 3]) if kind == "sphere" else (at[:, :3], at[:, 3:6], at[:, 6:9])


def off_surface(pts: np.ndarray, geo: tuple[np.ndarray, ...], kind: str) -> np.ndarray:
    """How far each point is from the emitter ``geo`` (`surface_at`): off its plane or sphere, or (flat ones) outside
    its outline (local x² + y² > 1, |x| or |y| > 1: measured by how far out, times the axes' size)."""
    if kind == "sphere":
        c, rad = geo
        return np.abs(np.linalg.norm(pts - c, axis=1) - rad)
    c, a, b = geo
    nrm = np.cross(a, b)
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    q = pts - c
    gram = [np.einsum("ij,ij->i", u, v) for u, v in ((a, a), (a, b), (b, b))]
    qa, qb = np.einsum("ij,ij->i", q, a), np.einsum("ij,ij->i", q, b)
    det = gram[0] * gram[2] - gram[1] ** 2
    lx, ly = (gram[2] * qa - gram[1] * qb) / det, (gram[0] * qb - gram[1] * qa) / det
    out = np.hypot(lx, ly) - 1 if kind == "disk" else np.maximum(np.abs(lx), np.abs(ly)) - 1
    return np.abs(np.einsum("ij,ij->i", q, nrm)) + np.maximum(out, 0.0) * np.sqrt(gram[0])


def emitter_pdf(xs: np.ndarray, pts: np.ndarray, geo: tuple[np.ndarray, ...], kind: str) -> np.ndarray:
    """The solid-angle pdf of a light sample at ``pts`` seen from ``xs`` of the emitter ``geo`` at its time: uniform in
    the cone of a sphere, uniform over the area of a disk or rectangle (two triangle lights of equal area and pmf)."""
    if kind == "sphere":
        c, rad = geo
        return 1.0 / (2 * np.pi * (1 - np.sqrt(1 - rad**2 / np.sum((c - xs) ** 2, axis=1))))
    c, a, b = geo
    n = np.cross(a, b)
    area = np.linalg.norm(n, axis=1) * (np.pi if kind == "disk" else 4.0)
    d = pts - xs
    d2 = np.sum(d * d, axis=1)
    cosl = np.abs(np.einsum("ij,ij->i", d, n)) / (np.sqrt(d2) * np.linalg.norm(n, axis=1))
    return d2 / (cosl * area)


def surface_normal(pts: np.ndarray, geo: tuple[np.ndarray, ...], kind: str) -> np.ndarray:
    if kind == "sphere":
        return (pts - geo[0]) / np.linalg.norm(pts - geo[0], axis=1)[:, None]
    n = np.cross(geo[1], geo[2])
    return n / np.linalg.norm(n, axis=1)[:, None]


@pytest.mark.parametrize("tables", [True, False], ids=["lane_tables", "records"])
@pytest.mark.parametrize("kind", ["disk", "sphere", "rectangle"])
def test_a_light_sample_at_a_random_time_lies_on_the_moved_emitter(kind, tables):
    d = turning(RECTANGLE) if kind == "rectangle" else over_a_floor(DISK if kind == "disk" else SPHERE, 4)
    d["shapes"] = d["shapes"][:1]  # the emitter alone: every occluded shadow ray would be its own
    scene = scene_at(validate_scene(d), FRAME)
    r = SceneRenderer(scene)
    assert r.compiled.has_motion and len(r.compiled.light_motion)
    rng = np.random.default_rng(11)
    n = 1500
    times = rng.uniform(0.0, 1.0, n)
    x = np.concatenate([rng.uniform((-1.5, -1.5, -0.3), (1.5, 1.5, 0.3), (n, 3)), times[:, None]], 1).astype(np.float32)
    us = rng.uniform(0.0, 1.0, (n, 4)).astype(np.float32)
    p, w = np.zeros((n, 4), np.float32), np.zeros((n, 4), np.float32)
    prelude = "" if tables else "#define SCENE_NO_LANE_TABLES 1\n"
    _run(r, prelude, "sample_at", [*r.device_geometry.kernel_args, *r.scene_buffers.kernel_args, x, us], n, [p, w])
    ok = p[:, 3] > 0
    assert ok.mean() > 0.4, ok.mean()  # (one-sided emitters facing down: the points see their front)
    pts, xs, t = p[ok, :3].astype(np.float64), x[ok, :3].astype(np.float64), times[ok]
    geo = surface_at(scene, 0, t, kind)
    size = float(np.abs(pts).max())
    off = off_surface(pts, geo, kind)
    assert off.max() < 2e-5 * size, off.max()
    # the emitter at the frame (the shutter's middle) is elsewhere for most: a point taken from it would fail
    assert np.mean(off_surface(pts, surface_at(scene, 0, np.full(len(t), 0.5), kind), kind) > 1e-3) > 0.4
    np.testing.assert_allclose(w[ok, 0], emitter_pdf(xs, pts, geo, kind), rtol=2e-3)  # its area / cone at the time
    assert not w[ok, 1].any(), int(w[ok, 1].sum())  # no shadow ray is stopped by the emitter it aims at
    if kind != "rectangle":  # (a rectangle is two triangle lights: which one holds a point is the kernel's)
        # light_pdf_at at the point, with the surface's normal there: the sample's own pdf (MIS weights agree)
        nrm = np.zeros((ok.sum(), 4), np.float32)
        nrm[:, :3] = surface_normal(pts, geo, kind)
        pdf = np.zeros(ok.sum(), np.float32)
        _run(r, prelude, "pdf_at", [*r.scene_buffers.kernel_args, x[ok], p[ok], nrm, np.int32(0)], int(ok.sum()), [pdf])
        np.testing.assert_allclose(pdf, w[ok, 0], rtol=2e-3)


@pytest.mark.parametrize("kind", ["disk", "sphere", "rectangle"])
def test_the_light_motion_table_holds_the_bvh_segments_own_words(kind):
    from kernels.layout import bvh as layout
    from worker.light_motion import LIGHT_DTYPE, LIGHT_FLOAT4S
    from worker.scene_compile import compile_scene

    d = turning(RECTANGLE) if kind == "rectangle" else over_a_floor(DISK if kind == "disk" else SPHERE, 4)
    d["camera"]["shutter"]["steps"] = 4  # (three segments: the segment bounds are not 0 and 1)
    cs = compile_scene(scene_at(validate_scene(d), FRAME))
    rec = cs.lights.reshape(cs.n_lights, -1).view(LIGHT_DTYPE)[:, 0]
    assert np.all(rec["segments"] == 3) and np.all(rec["flags"].astype(int) & PRIM_FLAG_MOVING)
    base = cs.n_lights * LIGHT_FLOAT4S
    for light in rec:
        rows = SPHERE_ROWS if kind == "sphere" else SURFACE_ROWS
        table = cs.light_motion[int(light["motion"]) - base :][: 3 * rows].reshape(3, rows, 4)
        if kind == "rectangle":
            mt = cs.moving_triangles
            w = {n: i for i, n in enumerate(layout.MOVING_TRIANGLE.rows)}
            at = int(np.nonzero(mt.index == int(light["index"]))[0][0])
            bvh = mt.records().reshape(3, len(mt), -1)[:, at]
            names = [f"{v}_x" for v in ("v0", "e1", "e2", "dv0", "de1", "de2")]
        elif kind == "disk":
            w = {n: i for i, n in enumerate(layout.MOVING_DISK.rows)}
            bvh = cs.disks.records().reshape(3, 1, -1)[:, 0]  # (the one disk: its three segment lanes)
            names = [f"{v}_x" for v in ("c0", "a0", "b0", "dc", "da", "db")]
        else:
            w = {n: i for i, n in enumerate(layout.MOVING_SPHERE.rows)}
            bvh = np.stack([cs.moving_spheres.segment_records(j)[0] for j in range(3)])
            names = ["c_x", "d_x"]
            assert np.array_equal(table[:, 1, 3], bvh[:, w["r0"]]) and np.array_equal(table[:, 2, 3], bvh[:, w["r1"]])
        assert np.array_equal(table[:, 0, :3], bvh[:, w["t_lo"] : w["t_lo"] + 3])  # (t_lo, t_hi, 1 / width), bit for bit
        for q, name in enumerate(names):
            assert np.array_equal(table[:, 1 + q, :3], bvh[:, w[name] : w[name] + 3]), name


def render_at(d: dict, **kw) -> np.ndarray:
    """Frame FRAME of ``d`` (float64 RGBA), with the path tracer's ``kw`` (a test ``prelude``) if any."""
    from service.imaging.assemble import FilmAccumulator
    from service.scene.tiles import tile_grid
    from worker.integrators.path import PathTracer

    scene = scene_at(validate_scene(d), FRAME)
    if not kw:
        return render_frame(scene)[0].rgba.astype(np.float64)
    r = SceneRenderer(scene)
    r.integrator = PathTracer(r.device, scene, r.device_geometry.kernel_args, r.scene_buffers.kernel_args, r.compiled.camera, **kw)
    acc = FilmAccumulator(scene.film)
    for t in tile_grid(scene.film):
        acc.add(r.render_tile(t))
    return acc.image().rgba.astype(np.float64)


@pytest.mark.parametrize("shape", [DISK, SPHERE], ids=["disk", "sphere"])
def test_a_moving_emitter_lights_the_floor_as_the_average_of_stills(shape):
    stills = average_of_stills(over_a_floor(shape, 16, shutter=(0.0, 0.0)), n=16)
    blur = render_at(over_a_floor(shape, 128))
    sharp = render_at(over_a_floor(shape, 64, shutter=(0.0, 0.0)))
    err, err_sharp = block_error(blur, stills, 8), block_error(sharp, stills, 8)
    # measured: disk 0.0012 against the sharp frame's 0.018, sphere 0.0025 against 0.056; sampled at the frame's
    # place, or with the frame's area in the pdf: 0.015-0.018 (docs/animation.md, moving emitters)
    assert err < 0.2 * err_sharp, (err, err_sharp)
    assert abs(blur[..., :3].mean() / stills[..., :3].mean() - 1) < 0.025


@pytest.mark.parametrize("shape", [DISK, SPHERE], ids=["disk", "sphere"])
def test_light_sampling_alone_and_bsdf_sampling_alone_agree(shape):
    d = over_a_floor(shape, 256)
    bsdf = render_at(d, prelude="#define PATH_BSDF_ONLY 1")[..., :3]
    nee = render_at(over_a_floor(shape, 64), prelude="#define PATH_NEE_ONLY 1")[..., :3]
    mis = render_at(over_a_floor(shape, 64))[..., :3]
    for image in (nee, mis):
        # measured: means within 0.5 % (disk), 1.4 % (sphere); 8×8-block error 3.5 % (disk), 2.3 % (sphere) of the
        # mean; with the frame's area in the light sample's pdf: 18-20 %
        assert abs(image.mean() / bsdf.mean() - 1) < 0.025, (image.mean(), bsdf.mean())
        err = np.abs(blocks(image, 8) - blocks(bsdf, 8)).mean() / bsdf.mean()
        assert err < 0.08, err


def test_a_moving_emitter_is_the_same_tiled_and_untiled():
    assert np.array_equal(render_at(over_a_floor(DISK, 4)), render_at(over_a_floor(DISK, 4, tile=8)))
    assert np.array_equal(render_at(over_a_floor(SPHERE, 4)), render_at(over_a_floor(SPHERE, 4, tile=8)))


def test_a_still_emitter_with_the_shutter_open_keeps_its_bits():
    from worker.scene_compile import compile_scene

    # a still disk lamp, and a rectangle sliding beneath the floor (no path reaches it): the program is built with
    # SCENE_MOTION and the shutter open, the light is still and has no motion rows
    d = over_a_floor(DISK, 8)
    d["shapes"][0] = {**DISK, "transform": [{"translate": [0, 0, 0.7]}]}
    d["shapes"].append({"type": "rectangle", "transform": [{"translate": [0, 0, -2]}]})
    d["animation"]["tracks"][0]["target"] = "shapes[2].transform"
    for key in d["animation"]["tracks"][0]["keys"]:
        key["value"]["translate"][2] = -2.0
    scene = scene_at(validate_scene(d), FRAME)
    cs = compile_scene(scene)
    assert cs.has_motion and not len(cs.light_motion) and len(cs.moving_triangles)
    closed = {**d, "camera": {**d["camera"], "shutter": {"open": 0.0, "close": 0.0}}}
    assert np.array_equal(render_frame(scene)[0].rgba, render_frame(scene_at(validate_scene(closed), FRAME))[0].rgba)


def sliding_point_light(kind: str, spp: int, shutter=(-0.5, 0.5), tile: int = 32) -> dict:
    """A point (or spot) light sliding 1.6 a frame along x over a diffuse floor, its position keyed (linear: K = 2)
    or on a Catmull-Rom arc through four keys (the box that steps beside it turns, so K > 2)."""
    d = over_a_floor({"type": "box", "min": [-0.1, -0.1, -0.1], "max": [0.1, 0.1, 0.1]}, spp, shutter, tile)
    d["shapes"][0]["material"] = {"type": "diffuse", "reflectance": 0.5}
    d["animation"]["tracks"][0]["keys"] = [
        {"frame": f, "value": {"translate": [0.6, 0.8, 0.3], "rotate": q_axis(80 * (f - 2))}} for f in (1, 2, 3)
    ]
    light = {"type": kind, "position": [0, 0, 0.6], "intensity": 1.5}
    if kind == "spot":
        light.update(target=[0, 0, 0], cutoff_angle=50.0)
    d["lights"] = [light]
    keys = [{"frame": f, "value": [1.6 * (f - 2), 0.3 * (f - 2) ** 2, 0.6]} for f in (0, 1, 2, 3, 4)]
    d["animation"]["end"] = 3
    d["animation"]["tracks"].append({"target": "lights[0].position", "interpolation": "catmull_rom", "keys": keys})
    return d


@pytest.mark.parametrize("kind", ["point", "spot"])
def test_a_keyed_point_light_is_blurred_as_the_average_of_stills(kind):
    scene = scene_at(validate_scene(sliding_point_light(kind, 4)), FRAME)
    steps = shutter_steps(scene)
    assert steps is not None and len(steps) > 2
    stills = average_of_stills(sliding_point_light(kind, 16, shutter=(0.0, 0.0)), n=16)
    blur = render_at(sliding_point_light(kind, 64))
    sharp = render_at(sliding_point_light(kind, 64, shutter=(0.0, 0.0)))
    err, err_sharp = block_error(blur, stills, 8), block_error(sharp, stills, 8)
    assert err < 0.2 * err_sharp, (err, err_sharp)
    assert np.array_equal(render_at(sliding_point_light(kind, 4)), render_at(sliding_point_light(kind, 4, tile=8)))
