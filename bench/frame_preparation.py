"""A sequence frame's preparation on a worker, with and without the scene reuse.

``python -m bench.frame_preparation [--frames 48] [--rounds 3] [--animation camera|material|light] [--scene S.json]``:
a sequence through a worker's `FrameRenderers`, each frame after the first prepared fresh
(``reuse_scene=False``: scene evaluation, compile, BVH lookup, scene buffers, integrator) and
reused, in interleaved rounds; medians of the per-frame wall and CPU (this process's threads)
times; then the parts of a fresh preparation (medians of 10 frames).

The sequence: ``--animation camera`` (default) is the fly-through of ``bench.farm --frames 48``
(128x128, 16 spp, 32-px tiles; reused frames: `SceneRenderer.with_camera`). ``material`` keys the
reflectance of the scene's first diffuse named material, ``light`` adds a point light to the scene
and keys its intensity and position (reused frames: `SceneRenderer.with_scene_buffers`, only the
changed buffers uploaded), on the Cornell box of the fly-through (its camera still) or on
``--scene``, a still scene file (the 100k statue: /tmp/hp-scenes/statue-100k-diffuse.json),
its film as given.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path


def per_frame(scene, device, reuse: bool, assets=None) -> tuple[float, float, int]:
    """(median wall, median CPU seconds, reuses) of frames 2.. of ``scene`` on a fresh FrameRenderers."""
    from service.scene import DEFAULT_LIMITS
    from worker.assets import AssetSource
    from worker.frame_renderers import FrameRenderers
    from worker.scene_cache import GeometryCache

    seq = FrameRenderers("bench", scene, assets or AssetSource(), device, GeometryCache(2), DEFAULT_LIMITS, reuse_scene=reuse)
    seq.renderer(seq.frames[0])
    walls, cpus = [], []
    for k in seq.frames[1:]:
        c0, t0 = time.process_time(), time.perf_counter()
        seq.renderer(k)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), seq.scene_reuses


def parts(scene, device, n: int = 10, assets=None) -> dict[str, float]:
    """Median seconds of a fresh frame's parts: evaluation, compile, scene buffers, integrator."""
    from service.scene import DEFAULT_LIMITS
    from service.scene.timeline import scene_at
    from worker.assets import AssetSource
    from worker.integrators import make_integrator
    from worker.render import SceneRenderer
    from worker.scene_compile import compile_scene
    from worker.scene_device import SceneBuffers

    assets = assets or AssetSource()
    frames = list(scene.animation.frames())
    out: dict[str, list[float]] = {"scene_at": [], "compile_scene": [], "SceneBuffers": [], "integrator": []}
    r = SceneRenderer(scene_at(scene, frames[0], DEFAULT_LIMITS), assets, device)
    for i in range(n):
        t0 = time.perf_counter()
        s = scene_at(scene, frames[1 + i % (len(frames) - 1)], DEFAULT_LIMITS)
        t1 = time.perf_counter()
        cs = compile_scene(s, assets)
        t2 = time.perf_counter()
        SceneBuffers(device, cs)
        device.queue.finish()
        t3 = time.perf_counter()
        make_integrator(device, s, cs, r.device_geometry.kernel_args, r.scene_buffers.kernel_args, None, bounds=r.geometry.bounds)
        t4 = time.perf_counter()
        for key, dt in zip(out, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            out[key].append(dt)
    return {k: statistics.median(v) for k, v in out.items()}


def animated(d: dict, kind: str, frames: int) -> dict:
    """The still scene ``d`` with a ``kind`` ("material" or "light") animation of ``frames`` frames."""
    d = json.loads(json.dumps(d))
    d.pop("animation", None)
    last = {"frame": frames}
    if kind == "material":
        name = next(n for n, m in d["materials"].items() if m.get("type") == "diffuse")
        keys = [{"frame": 1, "value": [0.9, 0.1, 0.1]}, {**last, "value": [0.1, 0.9, 0.1]}]
        tracks = [{"target": f"materials.{name}.reflectance", "interpolation": "linear", "keys": keys}]
    else:
        d["lights"] = [*d.get("lights", []), {"type": "point", "position": [0.3, 0.6, 0.4], "intensity": [0.5, 0.5, 0.5]}]
        i = len(d["lights"]) - 1
        intensity = [{"frame": 1, "value": [0.5] * 3}, {**last, "value": [2.0, 1.0, 0.2]}]
        position = [{"frame": 1, "value": [0.3, 0.6, 0.4]}, {**last, "value": [-0.3, 0.5, 0.4]}]
        tracks = [
            {"target": f"lights[{i}].intensity", "interpolation": "linear", "keys": intensity},
            {"target": f"lights[{i}].position", "interpolation": "linear", "keys": position},
        ]
    d["animation"] = {"start": 1, "end": frames, "fps": 24, "tracks": tracks}
    return d


def main() -> None:
    from bench.farm_frames import sequence
    from service.scene import validate_scene
    from worker.assets import AssetSource
    from worker.device import default_device

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--animation", choices=("camera", "material", "light"), default="camera")
    ap.add_argument("--scene", type=Path, default=None, help="a still scene file animated by --animation (material, light)")
    args = ap.parse_args()
    assets = AssetSource(args.scene.parent if args.scene else None)
    if args.animation == "camera":
        d = sequence(args.frames, 128, 16, 32)
    elif args.scene is not None:
        d = animated(json.loads(args.scene.read_text()), args.animation, args.frames)
    else:
        d = sequence(args.frames, 128, 16, 32)
        d.pop("animation")
        d = animated(d, args.animation, args.frames)
    scene = validate_scene(d)
    device = default_device()
    per_frame(scene, device, False, assets)  # the programs built
    runs: dict[bool, list[tuple[float, float, int]]] = {False: [], True: []}
    for _ in range(args.rounds):
        for reuse in (False, True):
            runs[reuse].append(per_frame(scene, device, reuse, assets))
    where = args.scene.name if args.scene else "Cornell box"
    print(f"{args.animation} animation of the {where}, {args.frames} frames, {args.rounds} interleaved rounds:")
    for reuse, label in ((False, "prepared fresh"), (True, f"{args.animation}-only reuse")):
        wall = statistics.median(r[0] for r in runs[reuse])
        cpu = statistics.median(r[1] for r in runs[reuse])
        print(f"{label:20s} per frame: wall {1000 * wall:6.2f} ms, CPU {1000 * cpu:6.2f} ms (reuses {runs[reuse][0][2]})")
    print("a fresh frame's parts (ms):", ", ".join(f"{k} {1000 * v:.2f}" for k, v in parts(scene, device, assets=assets).items()))


if __name__ == "__main__":
    main()
