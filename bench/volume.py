"""Volume-compositing throughput on the example volumes.

    python -m bench.volume                 # both examples at 256x192, 4 spp
    python -m bench.volume --width 128 --height 96 --spp 2 --repeat 3

For examples/volume-shells.json (64³ float32 grid, gradient shading, two
opaque shapes, a point light) and examples/volume-head.json (96³ uint8 CT-like
phantom, shading, headlight) it renders the frame in this process after a
warm-up render (program builds, first launches), then prints the camera
samples per second (Msamples/s), the volume samples — ray-marching steps,
each a trilinear fetch and a transfer-function lookup — per second
(Msteps/s, counted by the kernel itself), both per wall second and per CPU
second (the whole process, PoCL's threads included), and the steps per
camera sample. Steps are counted along camera rays only: the shadow rays that
carry the light of opaque surfaces through the volume (``volume.shadows``, on in
volume-shells) march it too, and their time is in the rates. All figures are
rates measured in this run; the PoCL that ran is printed first.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ("volume-shells.json", "volume-head.json")


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _scene(name: str, width: int, height: int, spp: int):
    from service.scene import validate_scene

    d = json.loads((ROOT / "examples" / name).read_text())
    d["film"].update(width=width, height=height)
    d["integrator"]["spp"] = spp
    return validate_scene(d)


def count_steps(renderer) -> int:
    """Segments marched over the whole frame: the kernel writes each sample's count to aov1.w."""
    import pyopencl as cl

    from service.scene.tiles import tile_grid

    spp = renderer.scene.integrator.spp
    total = 0
    for tile in tile_grid(renderer.scene.film):
        done = 0
        while done < spp:
            n = min(renderer.samples_per_pass, spp - done)
            renderer.integrator.launch(tile, done, n, renderer.samples)
            a = np.empty((tile.pixels * n, 4), np.float32)
            cl.enqueue_copy(renderer.device.queue, a, renderer.samples.aov1, is_blocking=True)
            total += int(a[:, 3].astype(np.int64).sum())
            done += n
    return total


def bench(name: str, width: int, height: int, spp: int, repeat: int) -> dict:
    from service.imaging.assemble import FilmAccumulator
    from service.scene.tiles import tile_grid
    from worker.assets import AssetSource
    from worker.render import SceneRenderer

    assets = AssetSource(ROOT / "examples")
    warm = _scene(name, 32, 24, 1)
    warm_r = SceneRenderer(warm, assets)
    for tile in tile_grid(warm.film):
        warm_r.render_tile(tile)
    scene = _scene(name, width, height, spp)
    t0 = time.perf_counter()
    renderer = SceneRenderer(scene, assets)
    prepare = time.perf_counter() - t0
    best = None
    for _ in range(repeat):
        acc = FilmAccumulator(scene.film)
        t0, c0 = time.perf_counter(), _cpu()
        for tile in tile_grid(scene.film):
            acc.add(renderer.render_tile(tile))
        wall, cpu = time.perf_counter() - t0, _cpu() - c0
        if best is None or wall < best[0]:
            best = (wall, cpu)
    image = acc.image()
    steps = count_steps(renderer)
    samples = width * height * spp
    return {
        "name": name,
        "wall": best[0],
        "cpu": best[1],
        "prepare": prepare,
        "samples": samples,
        "steps": steps,
        "grid": "x".join(str(n) for n in renderer.integrator.dims),
        "coverage": float(image.rgba[..., 3].mean()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description="volume compositing throughput on the example volumes")
    ap.add_argument("--width", type=int, default=256)
    ap.add_argument("--height", type=int, default=192)
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=2, help="timed renders per example (the fastest counts)")
    args = ap.parse_args()
    from worker.device import default_device

    dev = default_device()
    print(
        f"OpenCL: {dev.description()}; local size {dev.local_size}; "
        f"work-group method {os.environ.get('POCL_WORK_GROUP_METHOD', 'default')}; {os.cpu_count()} CPUs"
    )
    print(f"{args.width}x{args.height}, {args.spp} spp")
    print(
        f"{'example':<20} {'grid':>9} {'wall s':>7} {'Msamples/s':>11} {'Msteps/s':>9} {'Msteps/CPU-s':>13} "
        f"{'steps/sample':>13} {'prepare s':>10}"
    )
    for name in EXAMPLES:
        r = bench(name, args.width, args.height, args.spp, args.repeat)
        print(
            f"{name[:-5]:<20} {r['grid']:>9} {r['wall']:7.3f} {r['samples'] / r['wall'] / 1e6:11.3f} "
            f"{r['steps'] / r['wall'] / 1e6:9.2f} {r['steps'] / max(r['cpu'], 1e-9) / 1e6:13.2f} "
            f"{r['steps'] / r['samples']:13.1f} {r['prepare']:10.3f}"
        )


if __name__ == "__main__":
    main()
