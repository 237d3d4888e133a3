"""Ray-throughput benchmark of the intersection core, against Embree when available.

    python -m bench.rays                      # ~1M triangles, 1M rays per kind
    python -m bench.rays --triangles 100000 --rays 200000
    python -m bench.rays --mesh statue --triangles 100000 --no-embree   # a bench/meshes.py mesh
    python -m bench.rays --pocl pypi          # or debian: pick the PoCL (both may be installed)
    python -m bench.rays --mesh statue --triangles 100000 --count    # + per-ray node visits
    python -m bench.rays --scene /tmp/hp-scenes/statue-100k-diffuse.json --count

Prints the OpenCL platform that ran, the BVH build time of the generated mesh
(bench/meshes.py, fixed seed), then closest-hit Mrays/s for coherent primary
rays (pinhole camera, rays in 16x16 tile order) and incoherent rays (random
points on the surface, uniformly random directions), and any-hit Mrays/s for
shadow rays towards an area light; with `embreex` importable the same rays
through Embree (rtcIntersect1/rtcOccluded1 per ray, one thread) in the same
run, its commit time, the agreement of the hits, and the ratios ours / Embree,
per wall-clock second and per CPU second (time.process_time: the whole
process, PoCL's threads included). Each query runs --repeats times, ours and
Embree's, and the fastest run counts.

--count adds, per ray kind, what the walks did (a -DBVH_COUNT build of them,
kernels/geometry/trace_counts.cl): wide nodes tested, children entered, leaves and
leaf packets tested, and the timed query's CPU-ns per node test and per visit.
--scene FILE takes a clfarm scene's geometry (walls as parallelograms) instead of
--mesh, with the path tracer's ray kinds: the scene camera's rays, diffuse bounces
off every surface, shadow rays to its emitters (docs/benchmarks.md, "Node visits
per ray").

What was measured on the 2-vCPU development machine (shared with other jobs,
so compare per CPU-second; 1M triangles, 1M rays; ratios ours / Embree):

  final, PoCL 3.0-rc2 (PyPI)    primary 8.96 Mr/CPU-s (1.02x), incoherent 1.32 (1.29x),
                                shadow 1.60 (1.06x); build 0.69 s; Embree commit 0.17 s
  final, PoCL 3.1 (Debian)      primary 8.87 (1.01x), incoherent 1.36 (1.33x), shadow 1.64 (1.05x)
  wall clock (2 PoCL threads vs Embree's one): about 2x Embree on all three.

  steps (PoCL 3.0-rc2), incoherent / primary / shadow ratio per CPU-second:
  - BVH8, float4 packets of 4, OpenCL builtins used freely   0.57 / 0.53 / 0.55
  - no OpenCL builtin calls in hot code (PyPI PoCL calls every builtin, vload8,
    select, min, fabs, any, dot..., through the PLT; Debian's inlines them)  0.81 / 0.88 / 0.67
  - float8 packets of 8 triangles, leaves <= 8: +22 % / +13 % / +8 %
  - prefetching the entered children when two or more: +20 % / 0 / +16 %
  - optimal SAH collapse (DP) instead of greedy: 26k instead of 40k nodes, +5-10 %
  - lane masks to bits by one vmovmskps (AVX builtin, inline on both PoCLs) instead of
    OR reductions, at every node visit and packet test (issue 13): statue mesh
    (--mesh statue --triangles 100000, 200k-300k rays), medians of 8 interleaved runs at
    load average 13-20, base -> this: primary 8.35 -> 8.12, incoherent 1.27 -> 1.29,
    shadow 1.61 -> 1.74 Mr/CPU-s: all within this machine's noise (+-20 % run to run);
    kept as fewer instructions per node visit (the hot loop is bound by the node loads:
    perf puts ~10 % of bvh_trace's samples on the first row load).
  - forcing tri_packet_closest inline (always_inline, hit state in registers): no gain
    (medians of 3: primary 6.4 against the base's 7.3, incoherent 1.0 and 1.0), dropped.
  tried and dropped: 8-bit quantized 128-byte nodes (-11 % primary, 0 incoherent,
  -4 % shadow); distance-sorted any-hit (-6 % shadow); leaves <= 6 (-20 %) or 16
  (same as 8); packets of 4 with leaves of 8 (+3 %, below float8); 12 or 32 SAH bins
  and SAH packet costs 0.5-2.5 (within noise); POCL_WORK_GROUP_METHOD=cbs (neither
  PoCL here knows it: "Unknown work group generation method", falls back to auto).
  The triangle tolerance costs agreement at grazing incidence: with TRI_TOL = 2e-6,
  3 % of the primary rays hit a neighbouring triangle of Embree's; 1.5e-7: 0.26 %.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

TILE = 16


def _normalize(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def primary_rays(bounds: np.ndarray, width: int, height: int):
    """A pinhole camera looking across the scene from above one corner; rays in TILE x TILE tile order."""
    lo, hi = bounds
    center = (lo + hi) / 2
    ext = float(np.linalg.norm(hi - lo))
    eye = center + np.array([-0.55, -0.75, 0.45]) * ext
    fwd = _normalize(center + np.array([0.0, 0.0, -0.05]) * ext - eye)
    right = _normalize(np.cross(fwd, [0.0, 0.0, 1.0]))
    up = np.cross(right, fwd)
    return pinhole_rays(eye, fwd, right, up, 40.0, width, height)


def pinhole_rays(eye, fwd, right, up, fov: float, width: int, height: int):
    """Pinhole rays from ``eye`` through pixel centres (vertical ``fov`` degrees), in TILE x TILE tile order."""
    tan = np.tan(np.radians(fov) / 2)
    ty, tx = np.divmod(np.arange(((height + TILE - 1) // TILE) * ((width + TILE - 1) // TILE)), (width + TILE - 1) // TILE)
    ly, lx = np.divmod(np.arange(TILE * TILE), TILE)
    px = (tx[:, None] * TILE + lx[None, :]).ravel()
    py = (ty[:, None] * TILE + ly[None, :]).ravel()
    keep = (px < width) & (py < height)
    px, py = px[keep], py[keep]
    sx = ((px + 0.5) / width * 2 - 1) * tan * width / height
    sy = (1 - (py + 0.5) / height * 2) * tan
    d = fwd[None, :] + sx[:, None] * right[None, :] + sy[:, None] * up[None, :]
    return np.broadcast_to(eye, d.shape).astype(np.float32), _normalize(d).astype(np.float32)


def surface_points(tris: np.ndarray, n: int, rng: np.random.Generator):
    """Area-weighted random points on the mesh and their geometric normals."""
    t64 = tris.astype(np.float64)
    ng = np.cross(t64[:, 1] - t64[:, 0], t64[:, 2] - t64[:, 0])
    area = np.linalg.norm(ng, axis=1)
    idx = rng.choice(len(tris), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    b1, b2 = s * (1 - r2), s * r2
    t = t64[idx]
    p = t[:, 0] + b1[:, None] * (t[:, 1] - t[:, 0]) + b2[:, None] * (t[:, 2] - t[:, 0])
    return p, ng[idx] / area[idx, None]


def incoherent_rays(tris, bounds, n, rng):
    """Origins on the surface (offset off it along the normal), uniformly random directions."""
    p, nrm = surface_points(tris, n, rng)
    d = _normalize(rng.normal(size=(n, 3)))
    side = np.sign(np.sum(d * nrm, axis=1, keepdims=True))
    eps = 1e-5 * float(np.linalg.norm(bounds[1] - bounds[0]))
    o = p + nrm * side * eps
    return o.astype(np.float32), d.astype(np.float32)


def shadow_rays(tris, bounds, n, rng):
    """From surface points to random points of a square area light above the scene: d = light - o, tmax < 1."""
    p, nrm = surface_points(tris, n, rng)
    lo, hi = bounds
    ext = hi - lo
    light = np.stack(
        [
            lo[0] + ext[0] * (0.3 + 0.4 * rng.random(n)),
            lo[1] + ext[1] * (0.3 + 0.4 * rng.random(n)),
            np.full(n, hi[2] + 0.5 * ext[2]),
        ],
        1,
    )
    eps = 1e-5 * float(np.linalg.norm(ext))
    o = p + nrm * np.sign(np.sum((light - p) * nrm, axis=1, keepdims=True)) * eps
    return o.astype(np.float32), (light - o).astype(np.float32)


def scene_geometry(path: str):
    """A clfarm scene file's world-space triangles, parallelogram pairs, the emitters' triangles and
    its camera (worker/scene_compile.py): the geometry the path tracer traverses."""
    import json
    from pathlib import Path

    from service.scene import validate_scene
    from worker.assets import AssetSource
    from worker.scene_compile import compile_scene

    p = Path(path)
    scene = validate_scene(json.loads(p.read_text()))
    cs = compile_scene(scene, AssetSource(base_dir=p.parent))
    emitters = cs.triangles[cs.tri_info[:, 2] >= 0]
    return np.asarray(cs.triangles, np.float32), cs.parallelograms, emitters, scene.camera.model_dump()


def camera_rays(camera: dict, width: int, height: int):
    """The scene camera's pinhole rays through pixel centres, in TILE x TILE tile order."""
    eye = np.asarray(camera["eye"], np.float64)
    fwd = _normalize(np.asarray(camera["target"], np.float64) - eye)
    right = _normalize(np.cross(fwd, np.asarray(camera.get("up", (0.0, 1.0, 0.0)), np.float64)))
    up = np.cross(right, fwd)
    return pinhole_rays(eye, fwd, right, up, float(camera.get("fov", 40.0)), width, height)


def bounce_rays(tris, bounds, n, rng):
    """Diffuse bounces: area-weighted points on every surface (walls included), cosine-distributed
    directions about the geometric normal (the winding's side: the walls' inside, the meshes' outside)."""
    p, nrm = surface_points(tris, n, rng)
    r1, r2 = rng.random(n), rng.random(n)
    a = np.where(np.abs(nrm[:, :1]) > 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    t = _normalize(np.cross(nrm, a))
    b = np.cross(nrm, t)
    s, phi = np.sqrt(r1), 2 * np.pi * r2
    d = t * (s * np.cos(phi))[:, None] + b * (s * np.sin(phi))[:, None] + nrm * np.sqrt(1 - r1)[:, None]
    eps = 1e-5 * float(np.linalg.norm(bounds[1] - bounds[0]))
    return (p + nrm * eps).astype(np.float32), d.astype(np.float32)


def light_rays(tris, emitters, bounds, n, rng):
    """Shadow rays of light sampling: from points on the non-emitting surfaces to area-weighted points
    on the emitters, d = light - o, tmax < 1."""
    p, nrm = surface_points(tris, n, rng)
    q, _ = surface_points(emitters, n, rng)
    eps = 1e-5 * float(np.linalg.norm(bounds[1] - bounds[0]))
    o = p + nrm * np.sign(np.sum((q - p) * nrm, axis=1, keepdims=True)) * eps
    return o.astype(np.float32), (q - o).astype(np.float32)


def mirror_rays(q, tris, o, d, bounds):
    """The camera rays' mirror reflections off what they hit (a gold surface's next rays): from
    each hit point, d reflected about the hit triangle's geometric normal; misses are dropped."""
    t, _, _, prim = q.closest(o, d)
    hit = prim >= 0
    tri = tris[prim[hit]].astype(np.float64)
    n = _normalize(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    dd = d[hit].astype(np.float64)
    n = n * -np.sign(np.sum(n * dd, axis=1, keepdims=True))  # the side the ray came from
    r = dd - 2 * np.sum(dd * n, axis=1, keepdims=True) * n
    eps = 1e-5 * float(np.linalg.norm(bounds[1] - bounds[0]))
    p = o[hit] + dd * t[hit, None] + n * eps
    return p.astype(np.float32), r.astype(np.float32)


class Timer:
    def __enter__(self):
        self.w, self.c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self.w
        self.cpu = time.process_time() - self.c


def run_ours(q, rays, kind, repeats):
    import pyopencl as cl

    n = rays[0]
    fn = q.closest_buffers if kind == "closest" else q.occluded_buffers
    out = fn(rays)  # warm-up: compiles the work-group function for this local size
    q.device.queue.finish()
    best = None
    for _ in range(repeats):
        with Timer() as tm:
            fn(rays, out)
            q.device.queue.finish()
        if best is None or tm.wall < best.wall:
            best = tm
    if kind == "closest":
        res = np.empty((n, 4), np.float32)
        cl.enqueue_copy(q.device.queue, res, out)
        result = res[:, 3].view(np.int32).copy(), res[:, 0].copy()
    else:
        res = np.empty(n, np.int32)
        cl.enqueue_copy(q.device.queue, res, out)
        result = res.astype(bool), None
    return best, result


COUNT_FIELDS = ("nodes", "entered", "leaves", "packets")


def traversal_counts(q, rays, kind) -> np.ndarray:
    """Per-ray work of the closest-hit or any-hit walk: (n, 4) int32 of nodes tested,
    children entered, leaves visited and leaf packets tested (kernels/geometry/trace_counts.cl,
    built with -DBVH_COUNT; the timed queries run the plain build)."""
    import pyopencl as cl

    import kernels

    dev = q.device
    opts = ("-DBVH_COUNT",) + q.geometry.build_options()
    program = dev.program(kernels.source("geometry/trace_counts.cl"), opts)
    kernel = cl.Kernel(program, "count_closest" if kind == "closest" else "count_occluded")
    n, ob, db = rays
    out = cl.Buffer(dev.ctx, cl.mem_flags.WRITE_ONLY, max(n, 1) * 16)
    kernel(dev.queue, (dev.global_size(n),), (dev.local_size,), *q.dev_geometry.kernel_args, ob, db, np.int32(n), out)
    res = np.empty((max(n, 1), 4), np.int32)
    cl.enqueue_copy(dev.queue, res, out)
    return res[:n]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.rays", description=__doc__.split("\n")[0])
    ap.add_argument("--triangles", type=int, default=1_000_000, help="mesh size (about)")
    ap.add_argument("--rays", type=int, default=1_000_000, help="rays per kind")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--mesh", default="terrain", help="terrain (terrain_with_rocks) or a bench/meshes.py MESHES kind: statue, sphere")
    ap.add_argument("--repeats", type=int, default=2, help="timed runs of each query, ours and Embree's (best is kept)")
    ap.add_argument(
        "--wg-method",
        default=os.environ.get("POCL_WORK_GROUP_METHOD", ""),
        help="POCL_WORK_GROUP_METHOD (loopvec, cbs; PoCL 3.0-rc2 knows no cbs and says "
        "'Unknown work group generation method'); empty: PoCL's default",
    )
    ap.add_argument(
        "--pocl",
        default="",
        help="which OpenCL ICD to load: 'pypi' (the pocl-binary-distribution wheel), 'debian' "
        "(/etc/OpenCL/vendors/pocl.icd) or a path to an .icd file; empty: the ICD loader's choice",
    )
    ap.add_argument("--packet-width", type=int, default=None, help="leaf packet width (4 or 8)")
    ap.add_argument("--max-leaf", type=int, default=None, help="primitives per BVH leaf at most")
    ap.add_argument("--packet-cost", type=float, default=None, help="SAH cost of a leaf packet against a node test")
    ap.add_argument("--bins", type=int, default=None, help="SAH bins per axis")
    ap.add_argument("--options", default="", help="extra OpenCL build options")
    ap.add_argument(
        "--scene",
        default=None,
        help="a clfarm scene file instead of --mesh: its geometry (walls as parallelograms), the "
        "camera's rays, diffuse bounces off every surface and shadow rays to its emitters",
    )
    ap.add_argument("--no-embree", action="store_true")
    ap.add_argument(
        "--count",
        action="store_true",
        help="also count each ray's work (a -DBVH_COUNT build of the walks): nodes tested, children "
        "entered, leaves and leaf packets per ray, and ns of the timed query's CPU per node visit",
    )
    args = ap.parse_args(argv)

    if args.pocl:
        icd = {"debian": "/etc/OpenCL/vendors/pocl.icd"}.get(args.pocl, args.pocl)
        if args.pocl == "pypi":
            import importlib.util

            icd = os.path.join(os.path.dirname(importlib.util.find_spec("pyopencl").origin), ".libs", "pocl.icd")
        if not os.path.isfile(icd):
            ap.error(f"no ICD file {icd}")
        os.environ["OCL_ICD_VENDORS"] = icd  # before pyopencl loads the ICD loader
    if args.wg_method:
        os.environ["POCL_WORK_GROUP_METHOD"] = args.wg_method
        # PoCL's kernel cache is not keyed by the work-group method: keep one cache per method.
        from service.settings import get_settings

        os.environ["POCL_CACHE_DIR"] = str(get_settings().pocl_cache_dir) + f"-{args.wg_method}"

    from bench.meshes import MESHES, terrain_with_rocks
    from worker.device import default_device
    from worker.geometry import GeometryBuffers, RayQueries

    dev = default_device()
    print(f"device   : {dev.description()}")
    print(f"wg method: {os.environ.get('POCL_WORK_GROUP_METHOD', '(PoCL default)')}, local size {dev.local_size}")

    t0 = time.perf_counter()
    pairs = camera = emitters = None
    if args.scene:
        tris, pairs, emitters, camera = scene_geometry(args.scene)
        args.mesh = args.scene
    elif args.mesh == "terrain":
        tris = terrain_with_rocks(args.triangles, seed=args.seed)
    elif args.mesh in MESHES:
        v, f = MESHES[args.mesh][0](args.triangles)
        tris = np.asarray(v, np.float32)[f]
    else:
        ap.error(f"--mesh: unknown mesh {args.mesh!r} (terrain, {', '.join(MESHES)})")
    print(f"mesh     : {len(tris):,} triangles ({args.mesh}, seed {args.seed}), generated in {time.perf_counter() - t0:.2f} s")
    opts = {}
    if args.packet_width:
        opts["packet_width"] = args.packet_width
    if args.max_leaf:
        opts["max_leaf"] = args.max_leaf
    if args.packet_cost is not None:
        opts["packet_cost"] = args.packet_cost
    if args.bins:
        opts["bins"] = args.bins
    geo = GeometryBuffers.build(tris, np.zeros((0, 4), np.float32), pairs, **opts)
    st = geo.bvh.stats
    print(
        f"BVH build: {geo.build_seconds:.3f} s  ({st['wide_nodes']:,} 8-wide nodes, {st['packets']:,} packets of "
        f"{st['packet_width']}, lane fill {st['filled_lanes'] / (st['packets'] * st['packet_width']):.0%}, "
        f"wide depth {st['max_wide_depth']}, {geo.bvh.nodes.nbytes / 2**20 + geo.bvh.prims.nbytes / 2**20:.0f} MiB)"
    )
    with Timer() as tc:
        q = RayQueries(dev, geo, tuple(args.options.split()))
    print(f"upload + program: {tc.wall:.2f} s")

    rng = np.random.default_rng(args.seed + 1)
    side = int(round(np.sqrt(args.rays)))
    sets = (
        {
            "camera (coherent)": ("closest", *camera_rays(camera, side, side), 3.0e38),
            "bounce (diffuse)": ("closest", *bounce_rays(tris, geo.bounds, args.rays, rng), 3.0e38),
            "mirror (camera's)": ("closest", *mirror_rays(q, tris, *camera_rays(camera, side, side), geo.bounds), 3.0e38),
            "light (any hit)": ("occluded", *light_rays(tris, emitters, geo.bounds, args.rays, rng), 0.9999),
        }
        if args.scene
        else {
            "primary (coherent)": ("closest", *primary_rays(geo.bounds, side, side), 3.0e38),
            "incoherent": ("closest", *incoherent_rays(tris, geo.bounds, args.rays, rng), 3.0e38),
            "shadow (any hit)": ("occluded", *shadow_rays(tris, geo.bounds, args.rays, rng), 0.999),
        }
    )

    embree = None
    if not args.no_embree:
        try:
            from embreex import mesh_construction, rtcore_scene
        except ImportError:
            print("embree   : embreex not importable (pip install embreex) - Embree columns skipped")
        else:
            with Timer() as te:
                scene = rtcore_scene.EmbreeScene()
                mesh_construction.TriangleMesh(scene, tris)
            with Timer() as tcm:  # embreex commits the scene on the first query
                scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32))
            embree = scene
            print(f"embree   : mesh copy-in {te.wall:.2f} s, commit {tcm.wall:.3f} s (wall; {tcm.cpu:.3f} CPU-s)")

    rows = []
    for name, (kind, o, d, tmax) in sets.items():
        n = len(o)
        rays = q.upload_rays(o, d, tmax)
        tm, (res, tval) = run_ours(q, rays, kind, args.repeats)
        row = {"name": name, "n": n, "ours": tm, "hits": float(np.mean(res >= 0) if kind == "closest" else np.mean(res))}
        if args.count:
            row["counts"] = traversal_counts(q, rays, kind)
        if embree is not None:
            for _ in range(args.repeats):  # best of the same number of runs as ours
                with Timer() as te:
                    if kind == "closest":
                        eres = embree.run(o, d)
                    else:
                        eres = embree.run(o, d, dists=np.full(n, tmax, np.float32), query="OCCLUDED")
                if "embree" not in row or te.wall < row["embree"].wall:
                    row["embree"] = te
            if kind == "closest":
                mine = np.where(res == np.iinfo(np.int32).min, -1, res)
                row["agree"] = float(np.mean(mine == eres))
            else:
                row["agree"] = float(np.mean(res == (np.asarray(eres) >= 0)))
        rows.append(row)

    print()
    hdr = f"{'rays':<20}{'count':>10}{'hit %':>7}{'ours Mr/s':>11}{'/CPU-s':>8}"
    if embree is not None:
        hdr += f"{'Embree Mr/s':>13}{'/CPU-s':>8}{'ratio':>7}{'ratio/CPU':>10}{'agree %':>9}"
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        n = r["n"]
        ow, oc = n / r["ours"].wall / 1e6, n / r["ours"].cpu / 1e6
        line = f"{r['name']:<20}{n:>10,}{100 * r['hits']:>7.1f}{ow:>11.3f}{oc:>8.3f}"
        if embree is not None:
            ew, ec = n / r["embree"].wall / 1e6, n / r["embree"].cpu / 1e6
            line += f"{ew:>13.3f}{ec:>8.3f}{ow / ew:>7.2f}{oc / ec:>10.2f}{100 * r['agree']:>9.2f}"
        print(line)
    if args.count:
        print()
        hdr = f"{'per ray':<20}" + "".join(f"{f:>10}" for f in COUNT_FIELDS) + f"{'ns/node':>10}{'ns/visit':>10}"
        print(hdr)
        print("-" * len(hdr))
        for r in rows:
            mean = r["counts"].mean(axis=0)
            tot = r["counts"].sum(axis=0, dtype=np.int64)
            ns_node = r["ours"].cpu / max(int(tot[0]), 1) * 1e9
            ns_visit = r["ours"].cpu / max(int(tot[0] + tot[2]), 1) * 1e9
            print(f"{r['name']:<20}" + "".join(f"{m:>10.2f}" for m in mean) + f"{ns_node:>10.1f}{ns_visit:>10.1f}")
        print(
            "entered: children entered per ray over its node tests; ns/node: the timed query's CPU-s "
            "over the nodes tested (leaf work included); ns/visit: over nodes + leaves."
        )
    print()
    print(
        "Mr/s: million rays per wall-clock second; /CPU-s: per CPU second of the whole process "
        f"({dev.compute_units} PoCL threads; Embree runs one thread). ratio = ours / Embree."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
