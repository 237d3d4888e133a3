"""A sequence through the farm vs its frames as stills in-process: ``python -m bench.farm --frames 48``.

The fly-through (examples/animation/flythrough.json, its camera keys stretched
over frames 1..N as bench.animation does) at SIZE×SIZE and SPP samples:

* in-process: every frame rendered as ``clfarm render --frame K --in-process``
  would (``scene_at``, `render_frame`, the EXR written), one after the other in
  one process after a warm-up that pays the program build;
* through a local farm with 2 workers (private Redis, the API): wall time from
  the submit of the sequence to its last frame written, after warm-up jobs.

Printed: both wall times, the overhead (target ≤ 10 %), seconds per frame,
the BVH builds the workers made for the sequence (a camera-only animation:
one per worker, whatever N) next to the N the in-process loop makes, and the
CPU seconds of both (the in-process loop's; the farm's API, workers and
Redis), which a machine shared with other work skews less than wall time.

The two sides do not run alike on the cores: in-process is one process whose
PoCL has a thread per core (as `clfarm render --in-process` runs); the farm is
2 workers of cores/2 PoCL threads each (as `clfarm up --workers 2` starts
them) plus the API and Redis. So the wall-time overhead compares what a user
waits for each way, and the CPU overhead what each way costs the machine;
"cores busy" (CPU seconds / wall seconds) shows how much of the machine each
side kept busy: on a loaded machine the farm's 4 processes get a larger share
of it than the one in-process process, which flatters the farm's wall time.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from bench.farm import cpu_seconds

ROOT = Path(__file__).resolve().parents[1]
FLYTHROUGH = ROOT / "examples" / "animation" / "flythrough.json"

_IN_PROCESS = r"""
import json, sys, tempfile, time
from pathlib import Path
from service import __version__
from service.imaging.exr import frame_metadata, write_exr
from service.scene import validate_scene
from service.scene.timeline import scene_at
from worker.assets import AssetSource
from worker.device import default_device
from worker.render import render_frame
scene = validate_scene(json.loads(sys.stdin.read()))
warm = scene_at(scene, scene.animation.start)
warm = warm.model_copy(update={"film": warm.film.model_copy(update={"width": 32, "height": 32})})
render_frame(warm, AssetSource())
with tempfile.TemporaryDirectory() as tmp:
    t0, c0 = time.perf_counter(), time.process_time()
    for k in scene.animation.frames():
        still = scene_at(scene, k)
        image, seconds = render_frame(still, AssetSource())
        write_exr(Path(tmp) / f"f.{k:04d}.exr", image, frame_metadata(still, seconds, __version__), half=still.film.half)
    total, cpu = time.perf_counter() - t0, time.process_time() - c0
print(json.dumps({"seconds": total, "cpu_seconds": cpu, "device": default_device().description()}))
"""


def sequence(frames: int, size: int, spp: int, tile: int) -> dict:
    from bench.animation import stretched

    scene = stretched(json.loads(FLYTHROUGH.read_text()), frames)
    scene["film"].update(width=size, height=size, tile_size=tile)
    scene["integrator"]["spp"] = spp
    return scene


def in_process(scene: dict) -> dict:
    from service.localfarm import python_env

    out = subprocess.run(
        [sys.executable, "-c", _IN_PROCESS], input=json.dumps(scene), capture_output=True, text=True, env=python_env({}), check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _warm(scene: dict) -> dict:
    """A one-frame job of other geometry (the sequence's BVH is not cached by it): programs built."""
    warm = json.loads(json.dumps(scene))
    warm["film"].update(width=32, height=32)
    warm["integrator"]["spp"] = 1
    warm["animation"]["end"] = warm["animation"]["start"] + 1
    warm["shapes"] = warm["shapes"][:-1]
    return warm


def run(frames: int, size: int, spp: int, tile: int, tmp: Path, workers: int = 2, repeat: int = 1) -> None:
    """Print the comparison: ``repeat`` interleaved runs (in-process, farm, in-process, ...), medians."""
    from bench.farm import BenchFarm, wait_done

    scene = sequence(frames, size, spp, tile)
    refs, farms = [], []
    with BenchFarm(workers, tmp) as farm:
        warm = _warm(scene)
        for _ in range(workers):  # every worker builds its programs once
            wait_done(farm.client, farm.client.submit(warm, no_cache=True)["id"])
        for _ in range(repeat):
            refs.append(in_process(scene))
            c0 = {name: cpu_seconds(pid) for name, pid in farm.pids.items()}
            t0 = time.perf_counter()
            job = wait_done(farm.client, farm.client.submit(scene, no_cache=True)["id"])
            seconds = time.perf_counter() - t0
            farms.append((seconds, {name: cpu_seconds(pid) - c0[name] for name, pid in farm.pids.items()}, job))
    ref_wall = statistics.median(r["seconds"] for r in refs)
    ref_cpu = statistics.median(r["cpu_seconds"] for r in refs)
    wall = statistics.median(f[0] for f in farms)
    cpu_total = statistics.median(sum(f[1].values()) for f in farms)
    ratio = statistics.median(f[0] / r["seconds"] for f, r in zip(farms, refs, strict=True))
    cpu_ratio = statistics.median(sum(f[1].values()) / r["cpu_seconds"] for f, r in zip(farms, refs, strict=True))
    job = farms[0][2]  # the first run's BVH builds (later ones reuse the workers' BVHs of the same geometry)
    print(f"device: {refs[0]['device']}")
    n_tiles = (-(-size // tile)) ** 2
    print(
        f"fly-through, {frames} frames of {size}x{size} at {spp} spp, tiles {tile}x{tile} ({n_tiles} per frame, "
        f"{frames * n_tiles} tasks), median of {repeat}:"
    )
    print(f"  in-process, {frames} stills (render + EXR)  {ref_wall:8.2f} s   {ref_wall / frames:.3f} s/frame   BVH builds {frames}")
    print(
        f"  farm, {workers} workers, one sequence job     {wall:8.2f} s   {wall / frames:.3f} s/frame   BVH builds {job['bvh_builds']}"
        f"   overhead {100 * (ratio - 1):+6.1f} % ({1000 * (wall - ref_wall) / frames:+.1f} ms per frame)"
    )
    print(f"  frames done {job['frames_done']}/{job['frames']}")
    cores = os.cpu_count() or 1
    print(
        f"  in-process: 1 process of {cores} PoCL threads, cores busy {ref_cpu / ref_wall:.2f}; "
        f"farm: {workers} workers of {max(1, cores // workers)} PoCL thread(s) + API + Redis, cores busy {cpu_total / wall:.2f}"
    )
    # CPU time depends less on what else the machine runs (wall time does: on a shared
    # machine the farm's processes get more of it than the one in-process loop).
    last = farms[-1][1]
    print(
        f"  CPU seconds: in-process {ref_cpu:.2f}, farm {cpu_total:.2f} "
        f"(last run: {', '.join(f'{name} {c:.2f}' for name, c in last.items())}): overhead {100 * (cpu_ratio - 1):+.1f} %"
    )
