"""Photon mapping throughput, and the cost of a gather sample against a path-tracing sample.

``python -m bench.photon [--photons 1000000] [--spp 32] [--rounds 3] [--tile-stride 4]``
traces one pass of the caustic example (examples/caustic.json: a glass sphere under a
small light) and of the Cornell box, after a warm-up that pays for program builds, and
reports photons emitted/s and stored/s and the photon grid's build time.

Then it renders the same tiles (every ``--tile-stride``-th of the film) with the photon
gather and with the path tracer (the scene's own depth, next-event estimation),
interleaved tile by tile (gather tile, path tile, gather tile, ...) so that the load of
a shared machine falls on both alike, at ``--spp`` samples per pixel (32: the launch size
a 32-px tile gets in a real render, worker.render.MIN_PASS_ITEMS). Each round gives the
ratio gather-sample cost / path-sample cost, in CPU-seconds of the process (all threads)
and in wall seconds; the table prints the median over rounds (``gather/path``).
``--breakdown`` also renders the tiles with a gather built without its photon estimate
(-DPHOTON_GATHER_NO_ESTIMATE): the camera path and direct light of a gather sample, and
by difference what the photon search and sum cost. Prints which PoCL ran.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _time_tile(renderer, tile) -> tuple[float, float]:
    c0, t0 = time.process_time(), time.perf_counter()
    renderer.render_tile(tile)
    return time.process_time() - c0, time.perf_counter() - t0


def measure(path: Path, photons: int, spp: int, rounds: int, tile_stride: int, breakdown: bool = False) -> dict:
    from service.scene import validate_scene
    from service.scene.tiles import tile_grid
    from worker.integrators import photon as photon_integrator
    from worker.photon_map import build_grid
    from worker.render import SceneRenderer

    d = json.loads(path.read_text())
    integ = {**d.get("integrator", {}), "type": "photon", "photons": photons, "photon_tasks": 1, "passes": 1, "spp": spp}
    d["integrator"] = integ
    scene = validate_scene(d)
    r = SceneRenderer(scene)
    r.trace_photons(0, 0)  # warm-up build + launch
    t0 = time.perf_counter()
    stored = r.trace_photons(0, 0)
    trace_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    grid = build_grid(stored, r.integrator.radius(0), k=r.integrator.k)
    grid_s = time.perf_counter() - t0
    r.photon_source = lambda _pass: stored
    r._use_photon_pass(0)
    path_scene = dict(d, integrator={"type": "path", "spp": spp, "max_depth": scene.integrator.max_depth})
    pr = SceneRenderer(validate_scene(path_scene))
    nr = None  # the gather without its photon estimate (--breakdown)
    if breakdown:
        options = photon_integrator.BUILD_OPTIONS
        photon_integrator.BUILD_OPTIONS = (*options, "-DPHOTON_GATHER_NO_ESTIMATE")
        try:
            nr = SceneRenderer(scene)
        finally:
            photon_integrator.BUILD_OPTIONS = options
        nr.photon_source = lambda _pass: stored
        nr._use_photon_pass(0)
    tiles = tile_grid(scene.film)[::tile_stride]
    for renderer in (r, pr, nr):
        if renderer is not None:
            renderer.render_tile(tiles[0])
    cpu_ratios, wall_ratios = [], []
    g_cpu = g_wall = p_cpu = p_wall = n_cpu = 0.0
    for _ in range(rounds):
        gc = gw = pc = pw = 0.0
        for t in tiles:
            c, w = _time_tile(r, t)
            gc, gw = gc + c, gw + w
            c, w = _time_tile(pr, t)
            pc, pw = pc + c, pw + w
            if nr is not None:
                n_cpu += _time_tile(nr, t)[0]
        cpu_ratios.append(gc / pc)
        wall_ratios.append(gw / pw)
        g_cpu, g_wall, p_cpu, p_wall = g_cpu + gc, g_wall + gw, p_cpu + pc, p_wall + pw
    samples = rounds * spp * sum(t.pixels for t in tiles)
    return {
        "name": path.stem,
        "photons": photons,
        "stored": len(stored),
        "trace_s": trace_s,
        "grid_s": grid_s,
        "split": grid.split,
        "gather_cpu_us": g_cpu / samples * 1e6,
        "path_cpu_us": p_cpu / samples * 1e6,
        "gather_wall_us": g_wall / samples * 1e6,
        "path_wall_us": p_wall / samples * 1e6,
        "cpu_ratio": statistics.median(cpu_ratios),
        "wall_ratio": statistics.median(wall_ratios),
        "cpu_ratios": cpu_ratios,
        "no_estimate_cpu_us": n_cpu / samples * 1e6 if nr is not None else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description="photon pass and gather throughput; gather sample cost / path sample cost")
    ap.add_argument("--photons", type=int, default=1_000_000, help="photons emitted in the pass")
    ap.add_argument("--spp", type=int, default=32, help="samples per pixel of each timed tile (one launch)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds over the tiles; the ratio is their median")
    ap.add_argument("--tile-stride", type=int, default=4, help="time every n-th tile of the film")
    ap.add_argument("--cell-split", type=float, help="photon grid cells per r_max (default: chosen per map, worker.photon_map.cell_split)")
    ap.add_argument("--scene", action="append", help="examples/ file name (default: caustic.json and cornell-box.json)")
    ap.add_argument(
        "--breakdown", action="store_true", help="also time the gather without its photon estimate (camera path and direct light alone)"
    )
    args = ap.parse_args()
    from worker import photon_map
    from worker.device import default_device

    if args.cell_split:
        photon_map.CELL_SPLIT = args.cell_split

    print(f"device: {default_device().description()}")
    print(
        f"{'scene':<14} {'photons':>9} {'stored':>9} {'Mphotons/s':>10} {'stored M/s':>10} {'grid s':>7} "
        f"{'gather us':>9} {'path us':>8} {'gather/path cpu':>15} {'wall':>6}"
    )
    for name in args.scene or ["caustic.json", "cornell-box.json"]:
        m = measure(ROOT / "examples" / name, args.photons, args.spp, args.rounds, args.tile_stride, args.breakdown)
        print(
            f"{m['name']:<14} {m['photons']:>9} {m['stored']:>9} {m['photons'] / m['trace_s'] / 1e6:>10.2f} "
            f"{m['stored'] / m['trace_s'] / 1e6:>10.2f} {m['grid_s']:>7.2f} {m['gather_cpu_us']:>9.2f} "
            f"{m['path_cpu_us']:>8.2f} {m['cpu_ratio']:>15.2f} {m['wall_ratio']:>6.2f}"
            f"   (cells per r_max {m['split']:g}; rounds: {' '.join(f'{x:.2f}' for x in m['cpu_ratios'])})"
        )
        if m["no_estimate_cpu_us"] is not None:
            est = m["gather_cpu_us"] - m["no_estimate_cpu_us"]
            print(f"{'':<14} gather without the estimate {m['no_estimate_cpu_us']:.2f} us; the estimate {est:.2f} us")
    print("gather us / path us: CPU microseconds per sample (all threads); ratios: medians of interleaved rounds")


if __name__ == "__main__":
    main()
