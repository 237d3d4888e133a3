"""Path-tracing throughput on the Cornell box (max depth 8) or any scene file, against Mitsuba 3.

``python -m bench.pathtrace --scene FILE [--spp 16] [--rounds 3]`` renders a clfarm scene
file instead (bench/meshes.py writes mesh-heavy ones: ``python -m bench.meshes``), and
Mitsuba the same scene converted by bench/mitsuba_scene.py. Per renderer it prints
the render's rates, the preparation (ours: mesh load, world transform, BVH, uploads;
Mitsuba: ``load_dict``) in seconds and cores busy (CPU-s / wall-s), the total, and for
ours the peak RSS against the device buffers; the ratios to Mitsuba are per round,
the renderers interleaved, the load average printed with each round (the machine is
shared: compare ratios from one round). With ``bpy`` installed, Blender Cycles renders
the scene too (bench/cycles_scene.py: CPU, 2 fixed threads, no denoising, no adaptive
sampling, the same bounces), reported as the other anchors; without it a line says it
is skipped. Each round then times whole processes as a user runs them: ``clfarm render
SCENE --spp N --in-process`` against bench/mitsuba_scene.py's llvm_ad_rgb script (import,
load, render, write the EXR), and prints ours / Mitsuba's wall time (the target is
<= 1/1.5). ``--skip-scalar`` and ``--skip-cycles`` leave those anchors out;
``--end-to-end-only`` runs only those whole processes, ``--rounds`` times interleaved after
an untimed round that warms every cache, and prints their medians (wall, CPU, cores busy,
ours / Mitsuba's wall); ``--timeline`` then runs ours once more with ``CLFARM_TIMELINE=1``
and prints its phases (service/startup_timeline.py: wall since the process started, CPU-s,
thread).
docs/benchmarks.md has the figures and how they were measured.

Its peak RSS is that of a process that rendered the scene once before (the warm-up);
``python -m bench.memory`` reports the preparation's peak per case (first and second
``clfarm render --in-process``, farm workers that build or fetch the BVH).

``python -m bench.pathtrace [--spp 64]`` renders examples/cornell-box.json with
clfarm's path tracer and, when the ``mitsuba`` package is installed, the same scene
(``mi.cornell_box()``) with Mitsuba's ``scalar_rgb`` and ``llvm_ad_rgb`` variants
(the latter where a libLLVM is found). Each renderer runs in its own subprocess,
after a warm-up render that pays for program builds / JIT, so that wall and CPU
seconds are its own (every child runs with OPENBLAS_NUM_THREADS=1: numpy's BLAS
threads otherwise spin after scene setup, CPU time that is no renderer's). Prints
Msamples/s (wall and per CPU-second), the ratios of ours to each Mitsuba variant,
each image's RMSE against the 4096-spp reference tests/data/cornell-mitsuba.exr,
and which PoCL ran ours (``CLFARM_OPENCL_PLATFORM="PoCL 3.0-rc2"`` or ``"PoCL 3.1"``
picks one). Figures are ratios measured in the same run; the machine is shared,
so compare per-CPU-second rates and run it twice.

What the path tracer does for speed, and what was measured here on the way
(per CPU-second, Cornell box, PoCL 3.1 unless said; "bare" = the path kernel alone):

Kept
- SIMD across samples (kernels/integrators/path.cl): a work-item traces 16 paths
  (8 without AVX-512, below) in the lanes of float16 state, with one lane-generic text of the sampler, warps,
  camera, BSDFs and lights (kernels/core/lanes.cl; the scalar instance is what the
  chi-square tests run, tests/test_path_packets.py checks the 16-lane one against
  it). First version, with the packet queries below: bare 1.15 -> 1.6-1.7 Ms/CPU-s,
  the image equal to the scalar kernel's to 3e-6 (same random numbers).
- Packet ray queries (kernels/integrators/packet_trace.cl) for scenes of <= 512
  primitives: each BVH8 child box and each leaf triangle against all 16 rays at
  once, the core's exact Moller-Trumbore arithmetic and tolerance per pair. On the
  Cornell box (then one node over five leaves of 36 triangles) this is a brute force
  at full width: closest hit 94 -> 39 ns/ray, shadow rays 61 -> 26 ns/ray. No branch on
  "any lane hit this triangle" (+17 %: it was mispredicted for incoherent rays);
  edge scales per 8-triangle packet and the traversal inlined per query kind (+10 %).
- AVX-512 gathers (vgatherdps) for per-lane loads instead of lane loops through
  memory (+18 %); lane tables: lights, alias table and materials by field, read
  with one two-table register permute (vpermi2ps) when a scene has <= 32 of them
  (+5 %); precomputed triangle normals and hit points o + t d instead of three
  vertex gathers.
- Loops over set mask bits (ctz) instead of a branch per lane in scatters and
  refills (+8 %: the per-lane branches were mispredicted half the time).
- Lanes refill from a shared pool of 16 x 16 samples per work-item: a lane whose
  path ends takes the next sample (utilisation 84 % with 4 per lane -> 95 %).
  Paths here average 3.8 segments and 2.2 shadow rays.
- A queue of shadow rays traced 16 at a time (only ~60 % of the lanes need one at
  a bounce; their contributions are added to the sample's output): +8 %.
- vsqrtps and rsqrt14 + one Newton step for lane sqrt / rsqrt (+4 %); cached
  bit-reversed sample index; per-pixel / per-sample hash keys (lowbias32) instead
  of a pcg4d per request (+0.5 %, within noise; kept: simpler).
- Light selection by an alias table (one lookup, no binary search).
- Film: the splat became per-pixel tables of (2m+1)^2 filter-weighted sums, built by
  one work-item per tile pixel with float16 pairs of rows held in registers (the
  span and the filter type are compile-time constants) and resolved once per tile
  (film/splat.cl): once the path kernel was fast the old per-pass gather took ~25 %
  of a render, the tables ~7 % of the path kernel's time; no per-pass filter-weight
  buffer and no buffer fills per tile.
- Passes of >= 32k samples (MIN_PASS_ITEMS): half the launches.
Measured and left out
- 8 lanes (float8) instead of 16: 0.8x (on that machine, which had AVX-512). More
  samples per lane (32 vs 16): same. On the AVX2 machine of 2026-12-17 8 lanes won
  (box 1.26x, meshes 1.09-1.17x, medians of interleaved pairs): the lane count is now
  the CPU's (worker/integrators/path.py default_lanes; docs/benchmarks.md).
- A vpshufb nibble-table bit reversal: 5 % slower (LLVM already lowers the
  shift-and-mask reversal to vpshufb).
- Smaller BVH leaves for the packet traversal (max_leaf 4, 2, 1): 0.89x, 0.87x,
  0.72x: the node tests cost more than the leaf tests they cull.
- Packet traversal beyond ~500 primitives: per-lane traversal wins from ~1000
  triangles on (terrain scenes: 984 tris 2.46 vs 2.67, 3794 tris 1.66 vs 2.23).
- Not tried: a wavefront split into loop-free shading kernels (PoCL's loop
  vectoriser refuses their float3 code: LLVM 14/15 do not widen float3/float4).
- Parallelograms (kernels/geometry/parallelogram_intersector.cl): rectangles, quads
  and box faces whose corners close are one primitive instead of two triangles, the
  hit reported as the triangle half it lies in (nothing downstream changes); the
  Cornell box is 18 of them, in one leaf of 3 packets. Packet closest hit 38 -> 21
  ns/ray, shadow 26 -> 17; the whole render 3.1 -> 4.0 Ms/CPU-s (+29 %).
Figures before parallelograms (this machine, shared): ours 2.5-2.9 Ms/CPU-s, Mitsuba
scalar_rgb 0.66-0.68, llvm_ad_rgb 1.70-1.76. With them, --spp 128: ours 4.0 Ms/CPU-s,
6.4-7.3 Ms/s wall; 1.64-2.03x llvm_ad_rgb in wall samples/s and 2.09-2.27x per
CPU-second; the spread is the machine's (other runs), not the renderer's.
On 2026-12-17's machine (slower: llvm_ad_rgb 0.94-0.99 Ms/CPU-s), quiet, --spp 64 --rounds 3
--skip-scalar: ours 1.25-1.51 Ms/CPU-s, ours / llvm_ad_rgb 1.35x, 1.28x, 1.52x per CPU-second.

Mesh-heavy scenes (issue 13; Mitsuba's llvm_ad_rgb runs here with Debian's libLLVM 19,
LLVM_CANDIDATES): ``python -m bench.meshes --kinds statue`` then ``--scene
statue-100k-diffuse.json --spp 16 --rounds 3`` and the same for statue-1300k-glossy.json.
Measured 2026-12-17 on PyPI's PoCL 3.0-rc2 at load average 10-25 (eight engineers on two
cores: per-CPU-second figures are depressed and spread +-20 %, ratios are per round with
the renderers interleaved; "before" = the tree before the vmovmskps change in
kernels/geometry, "after" = with it), ours / llvm_ad_rgb per CPU-second:
- statue 99,768 triangles, diffuse: before 1.09x (ours 0.497, llvm 0.455 Ms/CPU-s; the only
  round where both ran), after 1.14x, 1.07x, 0.97x (ours 0.46-0.54, llvm 0.46-0.47).
- statue 1.3M triangles, gold conductor: before 0.97x, 0.66x, 0.63x (ours 0.36-0.38, llvm
  0.39-0.57), after 0.73x, 0.70x (ours 0.38-0.40, llvm 0.52-0.57).
- Cornell box: before 1.43x, 1.29x, 1.60x (64 spp), after 1.49x, 1.35x (32 spp); ours
  1.04-1.20 Ms/CPU-s here against 4.0 on a quiet machine, so the box's 2.0-2.4x of quiet
  runs is not comparable with these.
The 2x target over llvm_ad_rgb on meshes is not reached: the change is within the noise.
Where the time goes (perf, statue 100k, 32 spp, the render process): the path kernel is
61 % of the samples, and of those ~64 % are the per-lane BVH queries (bvh_trace 25 %,
bvh_occluded_at 19 %, the Cornell walls' parallelogram leaf 12 %, triangle packets 6 %),
the rest shading, sampling and the film; within bvh_trace the first row load of a node
takes ~10 % of its samples (memory latency, not arithmetic). Even free traversal would
make the kernel at most ~2.8x faster, so 2x llvm_ad_rgb needs both a faster traversal
(hiding node-load latency: two rays in flight per work-item, or sorted secondary rays)
and cheaper shading. Since then (docs/benchmarks.md, "Traversal"): the room's walls get a
leaf each (the wall leaf spanning the room was tested first by every ray) and the per-lane
queries keep two walks in flight; gold terrain 0.67-0.69x -> 0.74-0.75x, the statues within
the noise, 2x still far.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "data" / "cornell-mitsuba.exr"
LLVM_CANDIDATES = [
    "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1",
    "/usr/lib/x86_64-linux-gnu/libLLVM-19.so",
    "/usr/lib/x86_64-linux-gnu/libLLVM-15.so",
]


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def run_ours(spp: int, scene_path: str | None = None) -> tuple[np.ndarray, dict]:
    from service.scene import validate_scene
    from worker.assets import AssetSource
    from worker.device import default_device
    from worker.render import render_frame

    path = Path(scene_path) if scene_path else ROOT / "examples" / "cornell-box.json"
    assets = AssetSource(base_dir=path.parent)
    d = json.loads(path.read_text())
    d["integrator"]["spp"] = 1
    render_frame(validate_scene(d), assets)  # warm-up: program builds, first launches, the file cache
    d["integrator"]["spp"] = spp
    scene = validate_scene(d)
    timings: dict = {}
    t0, c0 = time.perf_counter(), _cpu()
    image, _ = render_frame(scene, assets, timings=timings)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    prep, prep_cpu = timings["prepare_seconds"], timings["prepare_cpu_seconds"]
    info: dict = {"device": default_device().description(), "work_group_method": os.environ.get("POCL_WORK_GROUP_METHOD", "default")}
    info |= {"prep": prep, "prep_cpu": prep_cpu, "total": wall, "total_cpu": cpu, "wall": wall - prep, "cpu": cpu - prep_cpu}
    info |= {"peak_rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, "device_bytes": timings["device_bytes"]}
    return image.rgba[..., :3], info


def run_mitsuba(variant: str, spp: int, scene_path: str | None = None) -> tuple[np.ndarray, dict]:
    if variant.startswith("llvm"):
        for path in LLVM_CANDIDATES:
            if os.path.exists(path):
                os.environ.setdefault("DRJIT_LIBLLVM_PATH", path)
                break
    import mitsuba as mi

    mi.set_variant(variant)
    if scene_path:
        from .mitsuba_scene import to_mitsuba

        d = to_mitsuba(scene_path)
    else:
        d = mi.cornell_box()
    np.array(mi.render(mi.load_dict(d), spp=1))  # warm-up (JIT for llvm, the file cache)
    t0, c0 = time.perf_counter(), _cpu()
    scene = mi.load_dict(d)
    prep, prep_cpu = time.perf_counter() - t0, _cpu() - c0
    image = np.array(mi.render(scene, spp=spp), dtype=np.float32)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    info: dict = {"device": f"mitsuba {mi.__version__} {variant}", "prep": prep, "prep_cpu": prep_cpu, "total": wall, "total_cpu": cpu}
    info |= {"wall": wall - prep, "cpu": cpu - prep_cpu, "peak_rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}
    return image[..., :3], info


def _read_exr(path: str) -> np.ndarray:
    import OpenImageIO as oiio

    return np.asarray(oiio.ImageBuf(str(path)).get_pixels(oiio.FLOAT), np.float32)[..., :3]


def run_cycles(spp: int, scene_path: str | None) -> tuple[np.ndarray, dict]:
    """Blender Cycles (bpy) on the CPU with 2 fixed threads (bench/cycles_scene.py). Its
    preparation is the scene's construction (Blender's mesh importers); Cycles syncs the
    scene and builds its BVH inside the render call, so that is in its render time."""
    import bpy

    from .cycles_scene import build_cycles, render_cycles

    if scene_path is None:
        raise SystemExit("cycles: the bench converts scene files only (--scene)")
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "cycles.exr")
        build_cycles(scene_path, 1)
        render_cycles(out)  # warm-up: the file cache, the kernels' first pages
        t0, c0 = time.perf_counter(), _cpu()
        build_cycles(scene_path, spp)
        prep, prep_cpu = time.perf_counter() - t0, _cpu() - c0
        render_cycles(out)
        wall, cpu = time.perf_counter() - t0, _cpu() - c0
        image = _read_exr(out)
    info: dict = {"device": f"cycles {bpy.app.version_string} CPU x2", "prep": prep, "prep_cpu": prep_cpu}
    info |= {"total": wall, "total_cpu": cpu}
    info |= {"wall": wall - prep, "cpu": cpu - prep_cpu, "peak_rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}
    return image, info


def child(which: str, spp: int, out: str, scene_path: str | None) -> None:
    if which == "plain":  # the Mitsuba dict of the scene as JSON, for the end-to-end script
        import mitsuba as mi

        from .mitsuba_scene import plain_dict

        mi.set_variant("scalar_rgb")
        Path(out).write_text(json.dumps(plain_dict(str(scene_path))))
        return
    if which == "ours":
        image, info = run_ours(spp, scene_path)
    elif which == "cycles":
        image, info = run_cycles(spp, scene_path)
    else:
        image, info = run_mitsuba(which, spp, scene_path)
    np.save(out, image)
    print(json.dumps(info))


def spawn(which: str, spp: int, scene_path: str | None = None) -> tuple[np.ndarray, dict] | None:
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "image.npy")
        # numpy's OpenBLAS threads spin for a while after any BLAS call (scene setup makes some):
        # that CPU time is no renderer's, so every child runs with one BLAS thread.
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
        cmd = [sys.executable, "-m", "bench.pathtrace", "--child", which, "--spp", str(spp), "--out", out]
        if scene_path:
            cmd += ["--scene", str(Path(scene_path).resolve())]
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env)
        if proc.returncode != 0:
            print(f"  {which}: failed ({proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else proc.returncode})")
            return None
        return np.load(out), json.loads(proc.stdout.strip().splitlines()[-1])


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def whole_process(cmd: list[str]) -> tuple[float, float] | None:
    """(wall s, CPU s) of a command run to its end, or None when it fails. Python may keep the
    bytecode of what it imports (a PYTHONDONTWRITEBYTECODE of the caller's is dropped): "warm
    caches" include Python's own, which a user's Python keeps by default, and without which an
    editable install compiles clfarm's ~250 modules from source in every process (~0.1 s here);
    Mitsuba's installed packages have theirs either way."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["OPENBLAS_NUM_THREADS"] = "1"
    t0, c0 = time.perf_counter(), _children_cpu()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if proc.returncode != 0:
        tail = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else proc.returncode
        print(f"  {' '.join(cmd[2:4])}: failed ({tail})")
        return None
    return wall, cpu


def end_to_end(scene_path: str, spp: int, plain: str | None, tmp: str) -> dict[str, tuple[float, float] | None]:
    """Whole processes, as a user runs them: `clfarm render SCENE --spp N --in-process` and
    the Mitsuba llvm_ad_rgb script of bench/mitsuba_scene.py (import, load, render, write)."""
    out = os.path.join(tmp, "e2e.exr")
    runs = {
        "clfarm render --in-process": whole_process(
            [sys.executable, "-m", "service.cli", "render", str(Path(scene_path).resolve()), "--spp", str(spp), "--in-process", "-o", out]
        )
    }
    if plain is not None:
        script = [sys.executable, "-m", "bench.mitsuba_scene", plain, "llvm_ad_rgb", str(spp), out]
        runs["mitsuba llvm_ad_rgb script"] = whole_process(script)
    return runs


def print_timeline(scene_path: str, spp: int, tmp: str) -> None:
    """One more `clfarm render SCENE --spp N --in-process` with ``CLFARM_TIMELINE=1``
    (service/startup_timeline.py): its phases as it printed them, wall since the process
    started, CPU-s and thread (what the start-up's critical path is made of)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update(OPENBLAS_NUM_THREADS="1", CLFARM_TIMELINE="1")
    out = os.path.join(tmp, "timeline.exr")
    cmd = [sys.executable, "-m", "service.cli", "render", str(Path(scene_path).resolve()), "--spp", str(spp), "--in-process", "-o", out]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env)
    print(f"the phases of one more `clfarm render --in-process` ({_load()}):")
    for line in proc.stderr.splitlines():
        if line.startswith("timeline "):
            print("  " + line[len("timeline ") :])
    if proc.returncode != 0:
        print(f"  failed ({proc.returncode})")


def end_to_end_rounds(scene_path: str, spp: int, rounds: int, skip_mitsuba: bool = False, timeline: bool = False) -> None:
    """`end_to_end` ``rounds`` times, the two processes interleaved, then the medians: wall, CPU
    and cores busy (CPU-s / wall-s of the whole process) of each, and ours / Mitsuba's wall per
    round and its median (the target is <= 1/1.5)."""
    import statistics

    tmp = tempfile.mkdtemp(prefix="clfarm-bench-")
    plain = None if skip_mitsuba else spawn_plain(scene_path, os.path.join(tmp, "mitsuba.json"))
    runs: dict[str, list[tuple[float, float]]] = {}
    ratios = []
    print(f"{Path(scene_path).name}, {spp} spp: whole processes, {rounds} rounds interleaved, {os.cpu_count()} CPUs, {_load()}")
    # one untimed round first: warm caches (PoCL's programs and their binaries, the prepared BVH, Python's bytecode, LLVM's JIT)
    end_to_end(scene_path, spp, plain, tmp)
    for rnd in range(rounds):
        e2e = end_to_end(scene_path, spp, plain, tmp)
        for label, got in e2e.items():
            if got is not None:
                runs.setdefault(label, []).append(got)
        line = "  ".join(f"{label}: {got[0]:.2f} s wall {got[1]:.2f} CPU-s" for label, got in e2e.items() if got is not None)
        mine, theirs = e2e.get("clfarm render --in-process"), e2e.get("mitsuba llvm_ad_rgb script")
        if mine is not None and theirs is not None:
            ratios.append(mine[0] / theirs[0])
            line += f"  ours / Mitsuba {ratios[-1]:.2f}"
        print(f"round {rnd + 1} ({_load()}): {line}")
    for label, got in runs.items():
        wall, cpu = statistics.median(w for w, _ in got), statistics.median(c for _, c in got)
        busy = statistics.median(c / w for w, c in got)
        print(f"end to end, whole process, median of {len(got)}: {label:<28} {wall:7.2f} s wall {cpu:7.2f} CPU-s (busy {busy:.2f})")
    if ratios:
        ratio = statistics.median(ratios)
        print(f"end to end, whole process: ours takes {ratio:.2f}x Mitsuba llvm_ad_rgb's wall time, median (target <= 0.67)")
    if timeline:
        print_timeline(scene_path, spp, tmp)


def spawn_plain(scene_path: str, out: str) -> str | None:
    cmd = [sys.executable, "-m", "bench.pathtrace", "--child", "plain", "--spp", "1", "--out", out]
    cmd += ["--scene", str(Path(scene_path).resolve())]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        why = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else proc.returncode
        print(f"  the Mitsuba end-to-end script's scene: failed ({why})")
        return None
    return out


def reference() -> np.ndarray:
    import OpenImageIO as oiio

    return np.asarray(oiio.ImageBuf(str(REFERENCE)).get_pixels(oiio.FLOAT), np.float64)[..., :3]


def _load() -> str:
    return "load average " + " ".join(f"{x:.1f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description="path-tracing throughput vs Mitsuba 3 (the Cornell box, or --scene FILE)")
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--scene", help="a clfarm scene file (mesh files as ply/obj, diffuse/conductor/dielectric, emissive shapes)")
    ap.add_argument("--rounds", type=int, default=1, help="runs of every renderer, interleaved (ratios per round)")
    ap.add_argument("--child")
    ap.add_argument("--out")
    ap.add_argument("--skip-mitsuba", action="store_true")
    ap.add_argument("--skip-scalar", action="store_true", help="no Mitsuba scalar_rgb (the slowest anchor)")
    ap.add_argument("--skip-cycles", action="store_true")
    ap.add_argument(
        "--end-to-end-only",
        action="store_true",
        help="with --scene: only the whole processes (clfarm render --in-process and the Mitsuba script), --rounds of them, medians",
    )
    ap.add_argument(
        "--timeline",
        action="store_true",
        help="with --end-to-end-only: then one more clfarm process with CLFARM_TIMELINE=1, its phases printed",
    )
    args = ap.parse_args()
    if args.child:
        child(args.child, args.spp, args.out, args.scene)
        return
    if args.end_to_end_only:
        if not args.scene:
            raise SystemExit("--end-to-end-only needs --scene")
        end_to_end_rounds(args.scene, args.spp, args.rounds, skip_mitsuba=args.skip_mitsuba, timeline=args.timeline)
        return
    if args.scene:
        d = json.loads(Path(args.scene).read_text())
        width, height, depth = d["film"]["width"], d["film"]["height"], d["integrator"].get("max_depth", 8)
        title, ref = f"{Path(args.scene).name} {width}x{height}", None
    else:
        width, height, depth, title, ref = 256, 256, 8, "Cornell box 256x256", reference()
    samples = width * height * args.spp
    names = ["ours"]
    if not args.skip_mitsuba:
        try:
            import mitsuba  # noqa: F401

            names += ["llvm_ad_rgb"] if args.skip_scalar else ["scalar_rgb", "llvm_ad_rgb"]
        except ImportError:
            print("mitsuba is not installed (pip install -e '.[bench]'): ours only")
    import importlib.util

    if args.skip_cycles:
        pass
    elif importlib.util.find_spec("bpy") is None:
        print("Blender Cycles: bpy is not installed, skipped (pip install bpy: see docs/benchmarks.md)")
    elif not args.scene:
        print("Blender Cycles: converts scene files only (--scene), skipped")
    else:
        names.append("cycles")
    plain = None
    tmp = tempfile.mkdtemp(prefix="clfarm-bench-")
    if args.scene and "llvm_ad_rgb" in names:
        plain = os.path.join(tmp, "mitsuba.json")
        if spawn_plain(args.scene, plain) is None:
            plain = None
    print(f"{title}, {args.spp} spp, max depth {depth} ({samples / 1e6:.2f} M samples), {os.cpu_count()} CPUs, {_load()}")
    for rnd in range(args.rounds):
        # interleaved: every renderer once per round
        runs: dict[str, tuple[np.ndarray, dict] | None] = {name: spawn(name, args.spp, args.scene) for name in names}
        first = runs.get("ours")
        if first is not None and rnd == 0:
            print(f"ours: {first[1]['device']}")
        if ref is None:  # a scene without a stored reference: compare with Mitsuba's image
            base = runs.get("llvm_ad_rgb") or runs.get("scalar_rgb")
            ref_name, ref_img = ("mitsuba", base[0]) if base else ("-", None)
        else:
            ref_name, ref_img = "ref", ref
        print(f"round {rnd + 1} ({_load()})")
        print(
            f"{'renderer':<40} {'wall s':>7} {'Msamples/s':>10} {'Ms/CPU-s':>9} {'RMSE vs ' + ref_name:>12} "
            f"{'prep s':>7} {'prep busy':>9} {'total s':>8} {'busy':>5}"
        )
        for run in runs.values():
            if run is None:
                continue
            image, info = run
            rmse = float(np.sqrt(np.mean((image - ref_img) ** 2))) if ref_img is not None and ref_img.shape == image.shape else float("nan")
            print(
                f"{info['device'][:40]:<40} {info['wall']:7.2f} {samples / info['wall'] / 1e6:10.3f} "
                f"{samples / max(info['cpu'], 1e-9) / 1e6:9.3f} {rmse:12.4f} {info['prep']:7.2f} "
                f"{info['prep_cpu'] / max(info['prep'], 1e-9):9.2f} {info['total']:8.2f} "
                f"{info['total_cpu'] / max(info['total'], 1e-9):5.2f}"
            )
        ours = runs.get("ours")
        if ours is None:
            continue
        o = ours[1]
        print(f"work-group method: {o['work_group_method']}")
        # The ratio means something for mesh-heavy scenes; a scene of a few primitives has next to no buffers.
        ratio = f" ({o['peak_rss'] / o['device_bytes']:.2f}x)" if o["device_bytes"] >= 2**20 else ""
        print(f"ours: peak RSS {o['peak_rss'] / 2**20:.0f} MiB, device buffers {o['device_bytes'] / 2**20:.1f} MiB{ratio}")
        if args.scene:
            e2e = end_to_end(args.scene, args.spp, plain, tmp)
            mine = e2e.get("clfarm render --in-process")
            for label, got in e2e.items():
                if got is not None:
                    busy = got[1] / max(got[0], 1e-9)
                    print(f"end to end, whole process: {label:<28} {got[0]:7.2f} s wall {got[1]:7.2f} CPU-s (busy {busy:.2f})")
            theirs = e2e.get("mitsuba llvm_ad_rgb script")
            if mine is not None and theirs is not None:
                print(f"end to end, whole process: ours takes {mine[0] / theirs[0]:.2f}x Mitsuba llvm_ad_rgb's wall time (target <= 0.67)")
        for name in ("scalar_rgb", "llvm_ad_rgb", "cycles"):
            other = runs.get(name)
            if other is not None:
                m = other[1]
                print(
                    f"ours / {'mitsuba ' if name != 'cycles' else ''}{name}: {m['wall'] / o['wall']:.2f}x samples/s (wall), "
                    f"{m['cpu'] / o['cpu']:.2f}x per CPU-second, {m['total'] / o['total']:.2f}x end to end (wall, prep + render), "
                    f"preparation {o['prep'] / max(m['prep'], 1e-9):.2f}x its load time"
                )


if __name__ == "__main__":
    main()
