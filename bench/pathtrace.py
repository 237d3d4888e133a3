"""Path-tracing throughput on the Cornell box (max depth 8), against Mitsuba 3.

``python -m bench.pathtrace [--spp 64]`` renders examples/cornell-box.json with
clfarm's path tracer and, when the ``mitsuba`` package is installed, the same scene
(``mi.cornell_box()``) with Mitsuba's ``scalar_rgb`` and ``llvm_ad_rgb`` variants
(the latter where a libLLVM is found). Each renderer runs in its own subprocess,
after a warm-up render that pays for program builds / JIT, so that wall and CPU
seconds are its own. Prints Msamples/s (wall and per CPU-second), the ratios of
ours to each Mitsuba variant, and each image's RMSE against the 4096-spp reference
tests/data/cornell-mitsuba.exr. Figures are ratios measured in the same run.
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
LLVM_CANDIDATES = ["/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1", "/usr/lib/x86_64-linux-gnu/libLLVM-19.so",
                   "/usr/lib/x86_64-linux-gnu/libLLVM-15.so"]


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
    info = {"device": default_device().description(),
            "work_group_method": os.environ.get("POCL_WORK_GROUP_METHOD", "default")}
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
        proc = subprocess.run([sys.executable, "-m", "bench.pathtrace", "--child", which, "--spp", str(spp), "--out", out],
                              cwd=ROOT, capture_output=True, text=True)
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
    print(f"{'renderer':<44} {'wall s':>8} {'Msamples/s':>11} {'Ms/CPU-s':>9} {'RMSE vs ref':>12}")
    for name, run in runs.items():
        if run is None:
            continue
        image, info = run
        rmse = float(np.sqrt(np.mean((image - ref) ** 2)))
        print(f"{info['device'][:44]:<44} {info['wall']:8.2f} {samples / info['wall'] / 1e6:11.3f} "
              f"{samples / max(info['cpu'], 1e-9) / 1e6:9.3f} {rmse:12.4f}")
    ours = runs.get("ours")
    if ours is not None:
        print(f"work-group method: {ours[1]['work_group_method']}")
        for name in ("scalar_rgb", "llvm_ad_rgb"):
            other = runs.get(name)
            if other is not None:
                print(f"ours / mitsuba {name}: {other[1]['wall'] / ours[1]['wall']:.2f}x samples/s (wall), "
                      f"{other[1]['cpu'] / ours[1]['cpu']:.2f}x per CPU-second")


if __name__ == "__main__":
    main()
