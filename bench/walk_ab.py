"""Same-process A/B of the BVH walks: one scene's geometry, two kernel trees, timed queries alternated.

    git archive main | tar -x -C /tmp/base          # the base tree (only its kernels/ is read)
    python -m bench.walk_ab --base /tmp/base --scene /tmp/hp-scenes/statue-100k-diffuse.json
    python -m bench.walk_ab --base /tmp/base --new /tmp/other --scene S --walk lanes --rounds 30

Separate processes timed one after the other (bench/rays.py, bench/pathtrace.py) move by
+-20 % on this shared machine; here both programs run on the same buffers in one process,
each query of base and new back to back (B N N B B N ...), so that the machine's drift
falls on both alike: the medians of the ratios are good to about 1-2 %.

--walk single: the geometry core's one-ray walks (kernels/geometry/trace_rays.cl:
bvh_trace / bvh_occluded_walk, as bench.rays and the scalar integrators use them).
--walk lanes: the path tracer's per-lane queries (kernels/integrators/packet_trace.cl,
LANES rays per work-item, two closest-hit walks in flight), in per-lane mode.

Both trees' programs are built against this tree's device layout (kernels/layout/) and read the
buffers of this tree's builder, unless --base-builds: then the base's own builder (its worker/,
.so files included, run in a child process there) writes the base's BVH and its own layout
heads the base's program, for a base whose leaf layout differs from this tree's.

The ray kinds are bench.rays --scene's: the camera's rays, diffuse bounces off every
surface, shadow rays to the emitters. Prints, per kind, how many rays' results differ
between the trees (a change of speed alone must print 0) and new / base speed per CPU
second (median, quartiles) over --rounds.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

LANES_KERNELS = r"""
#include "integrators/packet_trace.cl"

// The LANES rays from `base` (origin, time in w; direction) and which of them exist.
typedef struct { lv3 o, d; lf time; li active; } LaneRays;
inline LaneRays lane_rays(__global const float4* org, __global const float4* dir, int base, int n) {
    lf_lanes ox, oy, oz, dx, dy, dz, tm;
    li_lanes act;
    for (int l = 0; l < LANES; ++l) {
        const int i = min(base + l, n - 1);
        ox.a[l] = org[i].x; oy.a[l] = org[i].y; oz.a[l] = org[i].z; tm.a[l] = org[i].w;
        dx.a[l] = dir[i].x; dy.a[l] = dir[i].y; dz.a[l] = dir[i].z;
        act.a[l] = base + l < n ? -1 : 0;
    }
    LaneRays r;
    r.o = v3(ox.v, oy.v, oz.v); r.d = v3(dx.v, dy.v, dz.v); r.time = tm.v; r.active = act.v;
    return r;
}

__kernel void lanes_closest(GEOMETRY_PARAMS, __global const float4* org, __global const float4* dir, int n,
                            __global float4* out) {
    const int base = get_global_id(0) * LANES;
    if (base >= n) return;
    const SceneGeometry g = scene_geometry(GEOMETRY_PARAMS_ARGS);
    const LaneRays r = lane_rays(org, dir, base, n);
    lf t, u, v;
    li prim;
    li_lanes H, P;
    lf_lanes T;
    H.v = packet_closest(&g, 0, r.o, r.d, r.time, LF(0.0f), r.active, &t, &u, &v, &prim);
    T.v = t; P.v = prim;
    for (int l = 0; l < LANES; ++l)
        if (base + l < n) out[base + l] = (float4)(H.a[l] ? T.a[l] : -1.0f, 0.0f, 0.0f, as_float(P.a[l]));
}

__kernel void lanes_occluded(GEOMETRY_PARAMS, __global const float4* org, __global const float4* dir, int n,
                             __global float4* out) {
    const int base = get_global_id(0) * LANES;
    if (base >= n) return;
    const SceneGeometry g = scene_geometry(GEOMETRY_PARAMS_ARGS);
    const LaneRays r = lane_rays(org, dir, base, n);
    li_lanes H;
    H.v = packet_occluded(&g, 0, r.o, r.d, r.time, LF(0.0f), r.active);
    for (int l = 0; l < LANES; ++l)
        if (base + l < n) out[base + l] = (float4)(H.a[l] ? 1.0f : 0.0f, 0.0f, 0.0f, 0.0f);
}
"""


def _program(dev, root: Path, walk: str, lanes: int, options: tuple[str, ...], layout: str | None = None):
    """The program of one tree's kernels (kernels.ROOT pointed at it while its text is expanded),
    headed by ``layout`` (a device-layout prelude) in place of this tree's if given."""
    import kernels
    from kernels.layout import opencl_prelude

    saved = kernels.ROOT
    kernels.ROOT = root / "kernels"
    kernels._source.cache_clear()
    try:
        if walk == "single":
            text = kernels.source("geometry/trace_rays.cl")
        else:
            text = kernels.source_from_text(LANES_KERNELS, f"#define LANES {lanes}\n")
        if layout is not None:
            assert text.startswith(opencl_prelude())
            text = layout + text[len(opencl_prelude()) :]
        return dev.program(text, ("-cl-mad-enable",) + options if walk == "lanes" else options)
    finally:
        kernels.ROOT = saved
        kernels._source.cache_clear()


_BASE_BUILD = """
import pickle, sys
from bench import rays as R
from worker.geometry import GeometryBuffers
tris, pairs, _, _ = R.scene_geometry(sys.argv[1])
with open(sys.argv[2], "wb") as f:
    pickle.dump(GeometryBuffers.build(tris, None, pairs).bvh, f)
"""


def _base_layout(root: Path) -> str:
    """The device-layout prelude of the tree at ``root`` (a child process there)."""
    code = "from kernels.layout import opencl_prelude; import sys; sys.stdout.write(opencl_prelude())"
    env = dict(os.environ, PYTHONPATH=str(root))
    return subprocess.run([sys.executable, "-c", code], cwd=root, env=env, check=True, capture_output=True, text=True).stdout


def _base_bvh(root: Path, scene: str):
    """The BVH of the scene's geometry as the tree at ``root`` builds it (a child process there)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bvh.pickle"
        env = dict(os.environ, PYTHONPATH=str(root))
        subprocess.run([sys.executable, "-c", _BASE_BUILD, str(Path(scene).resolve()), str(out)], cwd=root, env=env, check=True)
        with out.open("rb") as f:
            return pickle.load(f)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.walk_ab", description=__doc__.split("\n")[0])
    ap.add_argument("--base", required=True, help="the base tree (a directory with kernels/)")
    ap.add_argument("--new", default=str(Path(__file__).resolve().parents[1]), help="the new tree (default: this one)")
    ap.add_argument("--scene", required=True, help="a clfarm scene file (its geometry, camera and emitters)")
    ap.add_argument("--walk", choices=("single", "lanes"), default="single")
    ap.add_argument("--lanes", type=int, default=8, help="rays per work-item for --walk lanes")
    ap.add_argument("--rays", type=int, default=150_000, help="bounce and shadow rays (camera: 400x400)")
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--base-builds", action="store_true", help="the base tree's builder writes the base's BVH (another layout)")
    args = ap.parse_args(argv)

    import pyopencl as cl

    from bench import rays as R
    from worker.device import default_device
    from worker.geometry import GeometryBuffers

    rng = np.random.default_rng(3)
    tris, pairs, emitters, camera = R.scene_geometry(args.scene)
    geo = GeometryBuffers.build(tris, np.zeros((0, 4), np.float32), pairs)
    dev = default_device()
    trees = {"base": args.base, "new": args.new}
    layouts = {"base": _base_layout(Path(args.base)) if args.base_builds else None, "new": None}
    progs = {name: _program(dev, Path(root), args.walk, args.lanes, geo.build_options(), layouts[name]) for name, root in trees.items()}
    gargs = {"new": geo.upload(dev).kernel_args}
    gargs["base"] = gargs["new"]
    if args.base_builds:
        gargs["base"] = dataclasses.replace(geo, bvh=_base_bvh(Path(args.base), args.scene)).upload(dev).kernel_args
    kinds = {
        "camera": ("closest", *R.camera_rays(camera, 400, 400), 3.0e38),
        "bounce": ("closest", *R.bounce_rays(tris, geo.bounds, args.rays, rng), 3.0e38),
        "light": ("occluded", *R.light_rays(tris, emitters, geo.bounds, args.rays, rng), 0.9999),
    }
    mf = cl.mem_flags
    jobs = {}
    for k, (kind, o, d, tmax) in kinds.items():
        n = len(o)
        org = np.zeros((n, 4), np.float32)
        org[:, :3], org[:, 3] = o, tmax
        dirs = np.zeros((n, 4), np.float32)
        dirs[:, :3] = d
        bufs = [cl.Buffer(dev.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a) for a in (org, dirs)]
        out = cl.Buffer(dev.ctx, mf.WRITE_ONLY, 16 * n)
        jobs[k] = (kind, n, {name: [*g, *bufs, np.int32(n), out] for name, g in gargs.items()}, out)

    def query(name: str, k: str) -> float:
        kind, n, kargs_of, _ = jobs[k]
        kargs = kargs_of[name]
        if args.walk == "single":
            kern = cl.Kernel(progs[name], "trace_closest" if kind == "closest" else "trace_occluded")
            gsize = dev.global_size(n)
        else:
            kern = cl.Kernel(progs[name], "lanes_closest" if kind == "closest" else "lanes_occluded")
            gsize = dev.global_size(-(-n // args.lanes))
        c = time.process_time()
        kern(dev.queue, (gsize,), (dev.local_size,), *kargs)
        dev.queue.finish()
        return time.process_time() - c

    def result(k: str) -> np.ndarray:
        kind, n, _, out = jobs[k]
        if kind == "occluded" and args.walk == "single":  # trace_occluded writes one int per ray
            flags = np.empty(n, np.int32)
            cl.enqueue_copy(dev.queue, flags, out)
            return flags[:, None]
        a = np.empty((n, 4), np.float32)
        cl.enqueue_copy(dev.queue, a, out)
        return a[:, [0, 3]]

    differ = {}
    for k in jobs:
        query("base", k)
        a = result(k)
        query("new", k)
        b = result(k)
        differ[k] = int((a.view(np.int32) != b.view(np.int32)).any(axis=1).sum())
    print(f"{Path(args.scene).stem}, walk {args.walk}: rays whose results differ: {differ}", flush=True)
    ratios: dict[str, list[float]] = {k: [] for k in jobs}
    for r in range(args.rounds):
        for k in jobs:
            if r % 2:
                tn, tb = query("new", k), query("base", k)
            else:
                tb, tn = query("base", k), query("new", k)
            ratios[k].append(tb / tn)
    summary = ", ".join(f"{k} {np.median(v):.3f} [{np.percentile(v, 25):.3f}-{np.percentile(v, 75):.3f}]" for k, v in ratios.items())
    print(f"new / base speed per CPU-s, median [quartiles] of {args.rounds}: {summary}; load {os.getloadavg()[0]:.1f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
