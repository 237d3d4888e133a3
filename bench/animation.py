"""What the animation contract costs the API: ``python -m bench.animation [--frames 24 240 2400]``.

For each frame count, the fly-through (examples/animation/flythrough.json,
its camera tracks stretched over the range) is validated as the submit route
does (`validate_scene`: every frame of the range evaluated and checked), and
one frame evaluated as `clfarm render --frame` does (`scene_at`). Printed: the
validation time with and without the animation block, the cost per frame, and
`scene_at`'s time. Best of 3 runs each, on whatever else this machine is doing.

``python -m bench.animation --refit [--triangles 200000] [--frames 10] [--turn 6] [--size 128] [--spp 8] [--rounds 3]``:
what a worker pays per frame for a moving mesh (worker/resident_geometry.py). A sheet of
``--triangles`` triangles (bench/motion_blur.py's) turns by ``--turn`` degrees a frame about an
oblique axis and slides, in front of 200 static spheres; frame k is prepared twice, interleaved:

* **refit**: as a worker's sequence does (a `GeometryCache`, the threshold off so that every
  frame refits frame 1's tree: the degradation is what is measured);
* **rebuilt**: a still of the same frame, its BVH built from scratch.

Printed per frame (medians of ``--rounds`` interleaved rounds, the order swapped each round): the
refit of frame 1's tree to frame k's triangles and a build of them, by themselves (wall and CPU
ms of the process: the builder's threads too), the SAH cost of the refit tree over the rebuilt
one's, and the render (all tiles on one lane; seconds and CPU seconds) with each tree and their
ratio; then the medians, and which frames the default ``bvh_refit_max_sah_ratio`` would rebuild.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from functools import partial
from pathlib import Path

from service.scene import validate_scene
from service.scene.timeline import scene_at

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "animation" / "flythrough.json"


def stretched(data: dict, frames: int) -> dict:
    """The example with its range 1..frames and its keys spread over it in the same proportions."""
    out = copy.deepcopy(data)
    old_end = out["animation"]["end"]
    out["animation"]["end"] = frames
    for track in out["animation"]["tracks"]:
        for key in track["keys"]:
            key["frame"] = 1 + (key["frame"] - 1) * (frames - 1) / (old_end - 1)
    return out


def best(fn, runs: int = 3) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def moving_mesh(triangles: int, frames: int, turn: float, size: int, spp: int) -> dict:
    """The refit bench's scene: the sheet turning by ``turn`` degrees a frame about an oblique axis and
    sliding, 200 static spheres in front, an environment and a point light."""
    import numpy as np

    from bench.motion_blur import sheet

    rng = np.random.default_rng(7)
    axis = np.array([1.0, 0.5, 2.0]) / np.linalg.norm([1.0, 0.5, 2.0])
    keys = []
    for k in range(1, frames + 1):
        half = np.radians(turn * (k - 1)) / 2
        rotate = [*(axis * np.sin(half)).tolist(), float(np.cos(half))]
        keys.append({"frame": k, "value": {"translate": [0.05 * (k - 1), 0, 0], "rotate": rotate}})
    centres = rng.uniform([-3, -3, 0], [3, 3, 1.5], (200, 3))
    spheres = [{"type": "sphere", "center": c.tolist(), "radius": float(rng.uniform(0.05, 0.15))} for c in centres]
    return {
        "name": "refit-bench",
        "camera": {"eye": [0, 0, 8], "target": [0, 0, 0], "fov": 55},
        "film": {"width": size, "height": size, "tile_size": 32},
        "integrator": {"type": "path", "spp": spp, "max_depth": 3, "seed": 1},
        "shapes": [sheet(triangles), *spheres],
        "lights": [{"type": "environment", "radiance": 0.5}, {"type": "point", "position": [2, 3, 6], "intensity": 40}],
        "animation": {"start": 1, "end": frames, "tracks": [{"target": "shapes[0].transform", "interpolation": "step", "keys": keys}]},
    }


def render_all(renderer) -> tuple[float, float]:
    """(seconds, CPU seconds of this process) to render every tile of the frame on one lane."""
    from service.scene import tile_grid

    t0, c0 = time.perf_counter(), time.process_time()
    for tile in tile_grid(renderer.scene.film):
        renderer.render_tile(tile)
    return time.perf_counter() - t0, time.process_time() - c0


def timed(fn) -> tuple[float, float]:
    """(seconds, CPU seconds of this process, every thread: the builder's too) of fn()."""
    t0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


def refit_bench(args) -> None:
    import statistics

    from service.settings import get_settings
    from worker.assets import AssetSource
    from worker.bvh.build import build_bvh
    from worker.bvh.refit import refit_bvh, sah_cost
    from worker.device import default_device
    from worker.render import SceneRenderer
    from worker.scene_cache import GeometryCache

    scene = validate_scene(moving_mesh(args.triangles, args.frames, args.turn, args.size, args.spp))
    device, assets = default_device(), AssetSource()
    cache: GeometryCache = GeometryCache(2, max_sah_ratio=float("inf"))  # refit every frame: measure the decay
    med = statistics.median

    def tree_sah(r) -> float:
        g = r.device_geometry
        return sah_cost(g.nodes.host_array, g.root, r.geometry.packet_width)

    render_all(SceneRenderer(scene_at(scene, 1), assets, device))  # compile the programs once
    threshold = get_settings().bvh_refit_max_sah_ratio
    rows = []
    first = None
    print(f"{args.triangles} triangles turning {args.turn} deg/frame, {args.size}x{args.size} at {args.spp} spp, {args.rounds} rounds")
    print(
        "frame  angle | BVH ms (CPU ms): refit       build | SAH refit/rebuilt | render s: refit  rebuilt  ratio"
        " | CPU s: refit  rebuilt  ratio"
    )
    for k in scene.animation.frames():
        still = scene_at(scene, k)
        rf = SceneRenderer(still, assets, device, geometry_cache=cache)  # as a worker's sequence: frame 1 built, then refit
        rb = SceneRenderer(still, assets, device)  # a still: built from scratch
        first = first or rf
        cs = rf.compiled
        src = first.device_geometry
        times: dict[str, list] = {"refit": [], "build": [], "render_rf": [], "render_rb": []}
        for i in range(args.rounds):  # interleaved, the order swapped every round: the load drifts
            pairs = cs.parallelograms if len(cs.parallelograms) else None
            jobs = {
                "refit": partial(refit_bvh, src.nodes.host_array, src.prims.host_array, src.root, 8, cs.triangles, cs.spheres),
                "build": partial(build_bvh, cs.triangles, cs.spheres, pairs=pairs),
                "render_rf": partial(render_all, rf),
                "render_rb": partial(render_all, rb),
            }
            for name in list(jobs) if i % 2 == 0 else list(jobs)[::-1]:
                times[name].append(timed(jobs[name]))
        m = {name: (med(t for t, _ in v), med(c for _, c in v)) for name, v in times.items()}
        row = dict(k=k, sah=tree_sah(rf) / tree_sah(rb), **m)
        row["rebuild"] = tree_sah(rf) > threshold * tree_sah(first)
        rows.append(row)
        print(
            f"{k:5d} {args.turn * (k - 1):6.1f} | {1e3 * m['refit'][0]:8.1f} ({1e3 * m['refit'][1]:6.1f}) {1e3 * m['build'][0]:7.1f} "
            f"({1e3 * m['build'][1]:6.1f}) | {row['sah']:10.3f}        | {m['render_rf'][0]:7.3f} {m['render_rb'][0]:8.3f} "
            f"{m['render_rf'][0] / m['render_rb'][0]:6.3f} | {m['render_rf'][1]:7.3f} {m['render_rb'][1]:8.3f} "
            f"{m['render_rf'][1] / m['render_rb'][1]:6.3f}" + ("   (frame 1: the same tree)" if k == scene.animation.start else "")
        )
    later = rows[1:] or rows
    print(
        f"medians, frames 2-{rows[-1]['k']}: refit {1e3 * med(r['refit'][0] for r in later):.1f} ms "
        f"(CPU {1e3 * med(r['refit'][1] for r in later):.1f}), build {1e3 * med(r['build'][0] for r in later):.1f} ms "
        f"(CPU {1e3 * med(r['build'][1] for r in later):.1f}); render refit/rebuilt "
        f"{med(r['render_rf'][0] / r['render_rb'][0] for r in later):.3f} "
        f"(CPU {med(r['render_rf'][1] / r['render_rb'][1] for r in later):.3f})"
    )
    rebuilt = [r["k"] for r in rows if r["rebuild"]]
    print(f"bvh_refit_max_sah_ratio {threshold}: a worker would rebuild at frames {rebuilt or 'none'} (SAH over frame 1's build)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, nargs="+", default=None, help="frame counts (validation); with --refit: one, the sequence's")
    parser.add_argument("--refit", action="store_true", help="the moving-mesh bench: refit vs rebuilt BVH per frame")
    parser.add_argument("--triangles", type=int, default=200_000)
    parser.add_argument("--turn", type=float, default=6.0, help="degrees the mesh turns per frame (--refit)")
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--spp", type=int, default=8)
    parser.add_argument("--rounds", type=int, default=3, help="interleaved repetitions per frame (--refit)")
    args = parser.parse_args()
    if args.refit:
        args.frames = (args.frames or [10])[0]
        return refit_bench(args)
    args.frames = args.frames or [24, 240, 2400]
    data = json.loads(EXAMPLE.read_text())
    still = copy.deepcopy(data)
    del still["animation"]
    base = best(lambda: validate_scene(still))
    print(f"validate_scene without animation: {base * 1e3:.1f} ms")
    for frames in args.frames:
        doc = stretched(data, frames)
        total = best(lambda doc=doc: validate_scene(doc))
        scene = validate_scene(doc)
        one = best(lambda scene=scene, frames=frames: scene_at(scene, frames // 2 + 1))
        print(
            f"{frames:6d} frames, {len(scene.animation.tracks)} tracks: validate {total * 1e3:8.1f} ms "
            f"({(total - base) / frames * 1e3:.3f} ms per frame), scene_at {one * 1e3:.2f} ms"
        )


if __name__ == "__main__":
    main()
