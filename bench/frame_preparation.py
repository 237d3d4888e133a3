"""A sequence frame's preparation on a worker, with and without the camera-only scene reuse.

``python -m bench.frame_preparation [--frames 48] [--rounds 3]``: the fly-through of
``bench.farm --frames 48`` (128x128, 16 spp, 32-px tiles) through a worker's `FrameRenderers`,
each frame after the first prepared fresh (``reuse_scene=False``: scene evaluation, compile,
BVH lookup, scene buffers, integrator) and reused (`SceneRenderer.with_camera`), in interleaved
rounds; medians of the per-frame wall and CPU (this process's threads) times; then the parts of
a fresh preparation (medians of 10 frames).
"""

from __future__ import annotations

import argparse
import statistics
import time


def per_frame(scene, device, reuse: bool) -> tuple[float, float, int]:
    """(median wall, median CPU seconds, reuses) of frames 2.. of ``scene`` on a fresh FrameRenderers."""
    from service.scene import DEFAULT_LIMITS
    from worker.assets import AssetSource
    from worker.frame_renderers import FrameRenderers
    from worker.scene_cache import GeometryCache

    seq = FrameRenderers("bench", scene, AssetSource(), device, GeometryCache(2), DEFAULT_LIMITS, reuse_scene=reuse)
    seq.renderer(seq.frames[0])
    walls, cpus = [], []
    for k in seq.frames[1:]:
        c0, t0 = time.process_time(), time.perf_counter()
        seq.renderer(k)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), seq.scene_reuses


def parts(scene, device, n: int = 10) -> dict[str, float]:
    """Median seconds of a fresh frame's parts: evaluation, compile, scene buffers, integrator."""
    from service.scene import DEFAULT_LIMITS
    from service.scene.timeline import scene_at
    from worker.assets import AssetSource
    from worker.integrators import make_integrator
    from worker.render import SceneRenderer
    from worker.scene_compile import compile_scene
    from worker.scene_device import SceneBuffers

    out: dict[str, list[float]] = {"scene_at": [], "compile_scene": [], "SceneBuffers": [], "integrator": []}
    r = SceneRenderer(scene_at(scene, 1, DEFAULT_LIMITS), AssetSource(), device)
    for i in range(n):
        t0 = time.perf_counter()
        s = scene_at(scene, 2 + i, DEFAULT_LIMITS)
        t1 = time.perf_counter()
        cs = compile_scene(s, AssetSource())
        t2 = time.perf_counter()
        SceneBuffers(device, cs)
        device.queue.finish()
        t3 = time.perf_counter()
        make_integrator(device, s, cs, r.device_geometry.kernel_args, r.scene_buffers.kernel_args, None, bounds=r.geometry.bounds)
        t4 = time.perf_counter()
        for key, dt in zip(out, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            out[key].append(dt)
    return {k: statistics.median(v) for k, v in out.items()}


def main() -> None:
    from bench.farm_frames import sequence
    from service.scene import validate_scene
    from worker.device import default_device

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    scene = validate_scene(sequence(args.frames, 128, 16, 32))
    device = default_device()
    per_frame(scene, device, False)  # the programs built
    runs: dict[bool, list[tuple[float, float, int]]] = {False: [], True: []}
    for _ in range(args.rounds):
        for reuse in (False, True):
            runs[reuse].append(per_frame(scene, device, reuse))
    for reuse, label in ((False, "prepared fresh"), (True, "camera-only reuse")):
        wall = statistics.median(r[0] for r in runs[reuse])
        cpu = statistics.median(r[1] for r in runs[reuse])
        print(f"{label:18s} per frame: wall {1000 * wall:6.2f} ms, CPU {1000 * cpu:6.2f} ms (reuses {runs[reuse][0][2]})")
    print("a fresh frame's parts (ms):", ", ".join(f"{k} {1000 * v:.2f}" for k, v in parts(scene, device).items()))


if __name__ == "__main__":
    main()
