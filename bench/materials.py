"""Throughput with the microfacet materials: samples per CPU-second, ours and Mitsuba 3's.

``python -m bench.materials [--runs 3] [--spp N] [--balls]`` renders
examples/materials.json (the row of material balls) and examples/hdri.json (lit by
the HDR sky alone) with clfarm's path tracer and with Mitsuba 3's ``scalar_rgb`` and
``llvm_ad_rgb`` variants (the scenes mapped by bench/mitsuba_example_scenes.py:
gltf_pbr as ``principled``, the rest plugin for plugin), each render in a process of
its own (PoCL's LLVM and Dr.Jit's do not share one), the renderers interleaved run
by run (A B C A B C ...), and prints each render, then the medians. ``--balls`` adds
the one-material scenes of bench/mitsuba_material_references.py (64 x 64). Every
render follows a warm-up render (program builds; llvm's JIT, at the same spp), and CPU seconds are the
process's own, all its threads (PoCL's, Dr.Jit's), with OPENBLAS_NUM_THREADS=1
(numpy's BLAS threads otherwise spin after scene setup). The last column is the
image's mean, so that one sees both renderers drew about the same picture.

``llvm_ad_rgb`` needs a libLLVM that Dr.Jit can load: Debian's ``libllvm19``
(``apt install libllvm19``), found by ``DRJIT_LIBLLVM_PATH`` (set to the first of
bench.pathtrace.LLVM_CANDIDATES that exists, /usr/lib/x86_64-linux-gnu/libLLVM.so.19.1,
unless already set). The LLVM 15 of the earlier runs aborted compiling these scenes
("Cannot select: fminimum"); LLVM 19 compiles them.

Measured here (2 cores shared with other work, load 12-19, PoCL CPU, Mitsuba 3.9.1
with LLVM 19; 3 interleaved runs, medians, Msamples per CPU-second;
``python -m bench.materials --runs 3``):

    scene (64 spp)              clfarm   scalar_rgb   llvm_ad_rgb   clfarm / llvm
    examples/materials.json      1.27       0.51         0.87           1.46
    examples/hdri.json           1.71       0.70         1.51           1.13

(runs: materials 1.16-1.45 / 0.51-0.56 / 0.81-0.90, hdri 1.63-2.01 / 0.70-0.74 /
1.23-1.63). The image means agree to 0.1 % on hdri.json and 0.7 % on materials.json
(its gltf_pbr ball is Mitsuba's principled there, its rough plastic Mitsuba's table).

Needs the ``bench`` extra (mitsuba).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from bench.pathtrace import LLVM_CANDIDATES, _cpu  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENES = ("examples/materials.json", "examples/hdri.json")
RENDERERS = ("clfarm", "scalar_rgb", "llvm_ad_rgb")


def _scene_dict(name: str, spp: int | None) -> tuple[dict, Path]:
    """(our scene document, its folder) of a scene file or of ``ball:CASE``."""
    if name.startswith("ball:"):
        from bench.mitsuba_material_references import CASES, OUR_SPP, scene

        return scene(CASES[name[5:]][0], spp or OUR_SPP), ROOT
    path = ROOT / name
    d = json.loads(path.read_text())
    if spp:
        d["integrator"]["spp"] = spp
    return d, path.parent


def _ours(d: dict, base: Path):
    from service.scene import validate_scene
    from worker.assets import AssetSource
    from worker.render import render_frame

    warm = json.loads(json.dumps(d))
    warm["integrator"]["spp"] = 1
    render_frame(validate_scene(warm), AssetSource(base))
    t0, c0 = time.perf_counter(), _cpu()
    image, _ = render_frame(validate_scene(d), AssetSource(base))
    return time.perf_counter() - t0, _cpu() - c0, image.rgba[..., :3]


def _mitsuba(name: str, d: dict, variant: str):
    import numpy as np

    if variant.startswith("llvm"):
        lib = next((p for p in LLVM_CANDIDATES if os.path.exists(p)), None)
        if lib is None and "DRJIT_LIBLLVM_PATH" not in os.environ:
            raise SystemExit("no libLLVM found: apt install libllvm19, or set DRJIT_LIBLLVM_PATH")
        if lib is not None:
            os.environ.setdefault("DRJIT_LIBLLVM_PATH", lib)
    import mitsuba as mi

    mi.set_variant(variant)
    spp = d["integrator"]["spp"]
    if name.startswith("ball:"):
        from bench.mitsuba_material_references import CASES, mitsuba_scene

        md = mitsuba_scene(CASES[name[5:]][1], spp)
    else:
        from bench.mitsuba_example_scenes import scene_to_mitsuba

        md = scene_to_mitsuba(d, (ROOT / name).parent)
    scene = mi.load_dict(md)
    # warm-up: for llvm at the same spp, so that the timed render reuses the kernels it compiled
    np.array(mi.render(scene, spp=spp if variant.startswith("llvm") else 1))
    t0, c0 = time.perf_counter(), _cpu()
    image = np.array(mi.render(scene, spp=spp))  # np.array: llvm evaluates lazily
    return time.perf_counter() - t0, _cpu() - c0, image[..., :3]


def time_one(name: str, renderer: str, spp: int | None) -> dict:
    """One render of scene `name` by `renderer` in this process, after a warm-up."""
    d, base = _scene_dict(name, spp)
    wall, cpu, image = _ours(d, base) if renderer == "clfarm" else _mitsuba(name, d, renderer)
    samples = d["film"]["width"] * d["film"]["height"] * d["integrator"]["spp"]
    return {"wall": wall, "cpu": cpu, "samples": samples, "mean": [round(float(x), 4) for x in image.reshape(-1, 3).mean(axis=0)]}


def _in_process(name: str, renderer: str, spp: int | None) -> dict | str:
    cmd = [sys.executable, "-m", "bench.materials", "--time-one", name, renderer]
    if spp:
        cmd += ["--spp", str(spp)]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    if proc.returncode != 0:
        return f"failed (exit {proc.returncode}): {(proc.stderr.strip().splitlines() or ['?'])[-1][:90]}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="interleaved runs of every renderer (medians are printed)")
    ap.add_argument("--spp", type=int, default=None, help="samples per pixel (default: each scene's own)")
    ap.add_argument("--scenes", nargs="*", default=list(SCENES), help="scene files (relative to the repository) or ball:CASE")
    ap.add_argument("--renderers", nargs="*", default=list(RENDERERS), choices=RENDERERS)
    ap.add_argument("--balls", action="store_true", help="also the one-material scenes of bench/mitsuba_material_references.py")
    ap.add_argument("--time-one", nargs=2, metavar=("SCENE", "RENDERER"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.time_one:
        print(json.dumps(time_one(*args.time_one, args.spp)))
        return
    scenes = list(args.scenes)
    if args.balls:
        from bench.mitsuba_material_references import CASES

        scenes += [f"ball:{n}" for n in CASES]
    rates: dict[tuple[str, str], list[float]] = {}
    print(f"{'render':<46} {'wall s':>7} {'Ms/s':>7} {'Ms/CPU-s':>9}  mean   ({os.cpu_count()} CPUs)", flush=True)
    for run in range(args.runs):
        for name in scenes:
            for renderer in args.renderers:
                r = _in_process(name, renderer, args.spp)
                label = f"{run + 1} {renderer} {name}"
                if isinstance(r, str):
                    print(f"{label:<46} {r}", flush=True)
                    continue
                n = r["samples"]
                per_cpu = n / max(r["cpu"], 1e-9) / 1e6
                rates.setdefault((name, renderer), []).append(per_cpu)
                print(f"{label:<46} {r['wall']:7.2f} {n / r['wall'] / 1e6:7.3f} {per_cpu:9.3f}  {r['mean']}", flush=True)
    print(f"\nmedians, Msamples per CPU-second ({args.runs} runs)")
    print(f"{'scene':<32}" + "".join(f"{r:>13}" for r in args.renderers) + "   clfarm / llvm")
    for name in scenes:
        med = {r: statistics.median(rates[(name, r)]) for r in args.renderers if (name, r) in rates}
        ratio = f"{med['clfarm'] / med['llvm_ad_rgb']:8.2f}" if {"clfarm", "llvm_ad_rgb"} <= med.keys() else ""
        print(f"{name:<32}" + "".join(f"{med[r]:13.3f}" if r in med else f"{'-':>13}" for r in args.renderers) + "   " + ratio)


if __name__ == "__main__":
    main()
