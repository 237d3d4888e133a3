"""Path-tracing throughput on the Cornell box (max depth 8), against Mitsuba 3.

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
  in the lanes of float16 state, with one lane-generic text of the sampler, warps,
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
- 8 lanes (float8) instead of 16: 0.8x. More samples per lane (32 vs 16): same.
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


def run_ours(spp: int) -> tuple[np.ndarray, dict]:
    from service.scene import validate_scene
    from worker.device import default_device
    from worker.render import render_frame

    d = json.loads((ROOT / "examples" / "cornell-box.json").read_text())
    d["integrator"]["spp"] = 1
    render_frame(validate_scene(d))  # warm-up: program builds, first launches
    d["integrator"]["spp"] = spp
    scene = validate_scene(d)
    t0, c0 = time.perf_counter(), _cpu()
    image, _ = render_frame(scene)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    info = {"device": default_device().description(), "work_group_method": os.environ.get("POCL_WORK_GROUP_METHOD", "default")}
    return image.rgba[..., :3], {"wall": wall, "cpu": cpu, **info}


def run_mitsuba(variant: str, spp: int) -> tuple[np.ndarray, dict]:
    if variant.startswith("llvm"):
        for path in LLVM_CANDIDATES:
            if os.path.exists(path):
                os.environ.setdefault("DRJIT_LIBLLVM_PATH", path)
                break
    import mitsuba as mi

    mi.set_variant(variant)
    d = mi.cornell_box()
    scene = mi.load_dict(d)
    np.array(mi.render(scene, spp=1))  # warm-up (JIT for llvm)
    t0, c0 = time.perf_counter(), _cpu()
    image = np.array(mi.render(scene, spp=spp), dtype=np.float32)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    return image[..., :3], {"wall": wall, "cpu": cpu, "device": f"mitsuba {mi.__version__} {variant}"}


def child(which: str, spp: int, out: str) -> None:
    image, info = run_ours(spp) if which == "ours" else run_mitsuba(which, spp)
    np.save(out, image)
    print(json.dumps(info))


def spawn(which: str, spp: int) -> tuple[np.ndarray, dict] | None:
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "image.npy")
        # numpy's OpenBLAS threads spin for a while after any BLAS call (scene setup makes some):
        # that CPU time is no renderer's, so every child runs with one BLAS thread.
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
        proc = subprocess.run(
            [sys.executable, "-m", "bench.pathtrace", "--child", which, "--spp", str(spp), "--out", out],
            cwd=ROOT,
            capture_output=True,
            text=True,
            env=env,
        )
        if proc.returncode != 0:
            print(f"  {which}: failed ({proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else proc.returncode})")
            return None
        return np.load(out), json.loads(proc.stdout.strip().splitlines()[-1])


def reference() -> np.ndarray:
    import OpenImageIO as oiio

    return np.asarray(oiio.ImageBuf(str(REFERENCE)).get_pixels(oiio.FLOAT), np.float64)[..., :3]


def main() -> None:
    ap = argparse.ArgumentParser(description="Cornell box path-tracing throughput vs Mitsuba 3")
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--child")
    ap.add_argument("--out")
    ap.add_argument("--skip-mitsuba", action="store_true")
    args = ap.parse_args()
    if args.child:
        child(args.child, args.spp, args.out)
        return
    samples = 256 * 256 * args.spp
    ref = reference()
    runs = {"ours": spawn("ours", args.spp)}
    if not args.skip_mitsuba:
        try:
            import mitsuba  # noqa: F401

            for variant in ("scalar_rgb", "llvm_ad_rgb"):
                runs[variant] = spawn(variant, args.spp)
        except ImportError:
            print("mitsuba is not installed (pip install -e '.[bench]'): ours only")
    print(f"Cornell box 256x256, {args.spp} spp, max depth 8 ({samples / 1e6:.2f} M samples), {os.cpu_count()} CPUs")
    if runs.get("ours") is not None:
        print(f"ours: {runs['ours'][1]['device']}")
    print(f"{'renderer':<44} {'wall s':>8} {'Msamples/s':>11} {'Ms/CPU-s':>9} {'RMSE vs ref':>12}")
    for run in runs.values():
        if run is None:
            continue
        image, info = run
        rmse = float(np.sqrt(np.mean((image - ref) ** 2)))
        print(
            f"{info['device'][:44]:<44} {info['wall']:8.2f} {samples / info['wall'] / 1e6:11.3f} "
            f"{samples / max(info['cpu'], 1e-9) / 1e6:9.3f} {rmse:12.4f}"
        )
    ours = runs.get("ours")
    if ours is not None:
        print(f"work-group method: {ours[1]['work_group_method']}")
        for name in ("scalar_rgb", "llvm_ad_rgb"):
            other = runs.get(name)
            if other is not None:
                print(
                    f"ours / mitsuba {name}: {other[1]['wall'] / ours[1]['wall']:.2f}x samples/s (wall), "
                    f"{other[1]['cpu'] / ours[1]['cpu']:.2f}x per CPU-second"
                )


if __name__ == "__main__":
    main()
