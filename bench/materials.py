"""Throughput with the microfacet materials: samples per CPU-second, ours and Mitsuba 3's.

``python -m bench.materials [--spp 64]`` renders examples/materials.json (the row
of material balls) with clfarm's path tracer, and each scene of
bench/mitsuba_material_references.py (one ball of a material on a floor, 64 x 64)
with ours and with Mitsuba's ``scalar_rgb`` variant, and ``llvm_ad_rgb`` with
``--llvm`` (this machine's libLLVM aborts the process compiling these scenes:
"Cannot select: fminimum"; bench.pathtrace's Cornell box runs in it). Every render follows a
warm-up render (program builds, JIT), and CPU seconds are the process's own
(OPENBLAS_NUM_THREADS=1: numpy's BLAS threads otherwise spin after scene setup).
The machine is shared: compare rates per CPU-second, and run it twice.
examples/materials.json has a glTF ball, which Mitsuba has no model of, so its
figure is ours alone.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from bench.pathtrace import LLVM_CANDIDATES, _cpu  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def ours(d: dict, spp: int) -> tuple[float, float]:
    """(wall s, CPU s) of one render of scene d at spp, after a 1-spp warm-up."""
    from service.scene import validate_scene
    from worker.render import render_frame

    warm = json.loads(json.dumps(d))
    warm["integrator"]["spp"] = 1
    render_frame(validate_scene(warm))
    d = {**d, "integrator": {**d["integrator"], "spp": spp}}
    scene = validate_scene(d)
    t0, c0 = time.perf_counter(), _cpu()
    render_frame(scene)
    return time.perf_counter() - t0, _cpu() - c0


def run_mitsuba(variant: str, bsdf: dict, spp: int) -> tuple[float, float]:
    from bench.mitsuba_material_references import mitsuba_scene

    if variant.startswith("llvm"):
        for path in LLVM_CANDIDATES:
            if os.path.exists(path):
                os.environ.setdefault("DRJIT_LIBLLVM_PATH", path)
                break
    import mitsuba as mi

    mi.set_variant(variant)
    scene = mi.load_dict(mitsuba_scene(bsdf, spp))
    import numpy as np

    np.array(mi.render(scene, spp=1))  # warm-up (JIT for llvm)
    t0, c0 = time.perf_counter(), _cpu()
    np.array(mi.render(scene, spp=spp))  # np.array: llvm evaluates lazily
    return time.perf_counter() - t0, _cpu() - c0


def row(name: str, samples: int, wall: float, cpu: float) -> None:
    print(f"{name:<48} {wall:8.2f} {samples / wall / 1e6:11.3f} {samples / max(cpu, 1e-9) / 1e6:9.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spp", type=int, default=64, help="examples/materials.json's spp")
    ap.add_argument("--ball-spp", type=int, default=256, help="the reference scenes' spp")
    ap.add_argument("--skip-mitsuba", action="store_true")
    ap.add_argument("--llvm", action="store_true", help="also Mitsuba's llvm_ad_rgb (here its libLLVM aborts on these scenes)")
    args = ap.parse_args()
    from bench.mitsuba_material_references import CASES, SIZE, scene

    print(f"{'render':<48} {'wall s':>8} {'Msamples/s':>11} {'Ms/CPU-s':>9}   ({os.cpu_count()} CPUs)")
    d = json.loads((ROOT / "examples" / "materials.json").read_text())
    px = d["film"]["width"] * d["film"]["height"]
    row(f"ours examples/materials.json {args.spp} spp", px * args.spp, *ours(d, args.spp))
    variants = []
    if not args.skip_mitsuba:
        try:
            import mitsuba  # noqa: F401

            variants = ["scalar_rgb", "llvm_ad_rgb"] if args.llvm else ["scalar_rgb"]
        except ImportError:
            print("mitsuba is not installed: ours only")
    n = SIZE * SIZE * args.ball_spp
    for name, (material, bsdf) in CASES.items():
        row(f"ours {name} {args.ball_spp} spp", n, *ours(scene(material, args.ball_spp), args.ball_spp))
        for v in variants:
            try:
                row(f"mitsuba {v} {name}", n, *run_mitsuba(v, bsdf, args.ball_spp))
            except Exception as e:  # noqa: BLE001 - a variant that cannot start (no LLVM) is reported, not fatal
                print(f"mitsuba {v}: {type(e).__name__}: {str(e).splitlines()[0][:80]}")


if __name__ == "__main__":
    main()
