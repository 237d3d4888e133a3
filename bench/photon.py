"""Photon mapping throughput: photons traced per second, gather seconds per megapixel.

``python -m bench.photon [--photons 1000000]`` traces one pass of the caustic example
(examples/caustic.json: a glass sphere under a small light) and of the Cornell box,
then gathers 1 spp over their films, after a warm-up that pays for program builds.
Reports photons emitted/s and stored/s, the grid build time, and gather seconds per
megapixel per sample, with the path tracer's seconds for the same pixels in the same
run as the reference ratio. Prints which PoCL ran.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def measure(path: Path, photons: int) -> dict:
    from service.scene import validate_scene
    from service.scene.tiles import tile_grid
    from worker.photon_map import build_grid
    from worker.render import SceneRenderer

    d = json.loads(path.read_text())
    d["integrator"] = {**d.get("integrator", {}), "type": "photon", "photons": photons, "photon_tasks": 1, "passes": 1, "spp": 1}
    scene = validate_scene(d)
    r = SceneRenderer(scene)
    r.trace_photons(0, 0)  # warm-up build + launch
    t0 = time.perf_counter()
    stored = r.trace_photons(0, 0)
    trace_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    build_grid(stored, r.integrator.radius(0))
    grid_s = time.perf_counter() - t0
    r._use_photon_pass(0)
    tiles = tile_grid(scene.film)
    r.render_tile(tiles[0])
    t0 = time.perf_counter()
    for t in tiles:
        r.render_tile(t)
    gather_s = time.perf_counter() - t0
    path_scene = dict(d, integrator={"type": "path", "spp": 1, "max_depth": scene.integrator.max_depth})
    pr = SceneRenderer(validate_scene(path_scene))
    pr.render_tile(tiles[0])
    t0 = time.perf_counter()
    for t in tiles:
        pr.render_tile(t)
    path_s = time.perf_counter() - t0
    mpix = scene.film.width * scene.film.height / 1e6
    return {
        "name": path.stem,
        "photons": photons,
        "stored": len(stored),
        "trace_s": trace_s,
        "grid_s": grid_s,
        "gather_s_per_mpix": gather_s / mpix,
        "path_s_per_mpix": path_s / mpix,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description="photon pass and gather throughput")
    ap.add_argument("--photons", type=int, default=1_000_000)
    args = ap.parse_args()
    from worker.device import default_device

    print(f"device: {default_device().description()}")
    print(
        f"{'scene':<14} {'photons':>9} {'stored':>9} {'Mphotons/s':>10} {'stored M/s':>10} {'grid s':>7} "
        f"{'gather s/MPix/spp':>17} {'path s/MPix/spp':>15}"
    )
    for name in ("caustic.json", "cornell-box.json"):
        m = measure(ROOT / "examples" / name, args.photons)
        print(
            f"{m['name']:<14} {m['photons']:>9} {m['stored']:>9} {m['photons'] / m['trace_s'] / 1e6:>10.2f} "
            f"{m['stored'] / m['trace_s'] / 1e6:>10.2f} {m['grid_s']:>7.2f} {m['gather_s_per_mpix']:>17.2f} "
            f"{m['path_s_per_mpix']:>15.2f}"
        )


if __name__ == "__main__":
    main()
