"""A sequence through the farm vs its frames as stills in-process: ``python -m bench.farm --frames 48``.

The fly-through (examples/animation/flythrough.json, its camera keys stretched
over frames 1..N as bench.animation does) at SIZE×SIZE and SPP samples:

* in-process: every frame rendered as ``clfarm render --frame K --in-process``
  would (``scene_at``, `render_frame`, the EXR written), one after the other in
  one process after a warm-up that pays the program build;
* through a local farm with 2 workers (private Redis, the API): wall time from
  the submit of the sequence to its last frame written, after warm-up jobs.

Printed: the wall times, the overhead (target ≤ 10 %), seconds per frame,
the BVH builds the workers made for the sequence (a camera-only animation:
one per worker, whatever N) next to the N the in-process loop makes, and the
CPU seconds of each side (the in-process loop's; the farm's API, workers and
Redis), which a machine shared with other work skews less than wall time.
The in-process loop runs twice per repeat: as `clfarm render --in-process`
runs (a PoCL thread per core) and with one PoCL thread, as each farm worker
runs: the second is the like-for-like CPU reference for the workers' side.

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


def in_process(scene: dict, threads: int | None = None) -> dict:
    """The frames rendered as stills in a subprocess (PoCL limited to ``threads`` threads when given)."""
    from service.localfarm import python_env

    env = python_env({"POCL_MAX_PTHREAD_COUNT": str(threads)} if threads else {})
    out = subprocess.run([sys.executable, "-c", _IN_PROCESS], input=json.dumps(scene), capture_output=True, text=True, env=env, check=True)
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
    """Print the comparison: ``repeat`` interleaved runs (in-process, in-process with 1 PoCL thread,
    farm, in-process, ...), medians."""
    from bench.farm import BenchFarm, wait_done

    scene = sequence(frames, size, spp, tile)
    refs, refs1, farms = [], [], []
    with BenchFarm(workers, tmp) as farm:
        warm = _warm(scene)
        for _ in range(workers):  # every worker builds its programs once
            wait_done(farm.client, farm.client.submit(warm, no_cache=True)["id"])
        for _ in range(repeat):
            refs.append(in_process(scene))
            refs1.append(in_process(scene, threads=1))
            c0 = {name: cpu_seconds(pid) for name, pid in farm.pids.items()}
            t0 = time.perf_counter()
            job = wait_done(farm.client, farm.client.submit(scene, no_cache=True)["id"])
            seconds = time.perf_counter() - t0
            farms.append((seconds, {name: cpu_seconds(pid) - c0[name] for name, pid in farm.pids.items()}, job))
    med = statistics.median
    ref_wall, ref_cpu = med(r["seconds"] for r in refs), med(r["cpu_seconds"] for r in refs)
    ref1_wall, ref1_cpu = med(r["seconds"] for r in refs1), med(r["cpu_seconds"] for r in refs1)
    wall = med(f[0] for f in farms)
    cpu_total = med(sum(f[1].values()) for f in farms)
    ratio = med(f[0] / r["seconds"] for f, r in zip(farms, refs, strict=True))
    cpu_ratio = med(sum(f[1].values()) / r["cpu_seconds"] for f, r in zip(farms, refs, strict=True))
    cpu_ratio1 = med(sum(f[1].values()) / r["cpu_seconds"] for f, r in zip(farms, refs1, strict=True))
    render_cpu = med(sum(c for name, c in f[1].items() if name.startswith("worker")) for f in farms)
    farm_only = med(sum(c for name, c in f[1].items() if not name.startswith("worker")) for f in farms)
    job = farms[0][2]  # the first run's BVH builds (later ones reuse the workers' BVHs of the same geometry)
    print(f"device: {refs[0]['device']}")
    n_tiles = (-(-size // tile)) ** 2
    cores = os.cpu_count() or 1
    print(
        f"fly-through, {frames} frames of {size}x{size} at {spp} spp, tiles {tile}x{tile} ({n_tiles} per frame, "
        f"{frames * n_tiles} tasks), median of {repeat}:"
    )
    print(
        f"  in-process, {frames} stills (render + EXR), {cores} PoCL threads {ref_wall:8.2f} s   {ref_wall / frames:.3f} s/frame"
        f"   CPU {ref_cpu:6.2f} s   cores busy {ref_cpu / ref_wall:.2f}   BVH builds {frames}"
    )
    print(
        f"  in-process, the same, 1 PoCL thread           {ref1_wall:8.2f} s   {ref1_wall / frames:.3f} s/frame"
        f"   CPU {ref1_cpu:6.2f} s   cores busy {ref1_cpu / ref1_wall:.2f}"
    )
    print(
        f"  farm, {workers} workers of {max(1, cores // workers)} PoCL thread(s), one job  {wall:8.2f} s   {wall / frames:.3f} s/frame"
        f"   CPU {cpu_total:6.2f} s   cores busy {cpu_total / wall:.2f}   BVH builds {job['bvh_builds']}"
    )
    print(f"  frames done {job['frames_done']}/{job['frames']}")
    print(
        f"  wall overhead vs in-process ({cores} threads): {100 * (ratio - 1):+.1f} %"
        f" ({1000 * (wall - ref_wall) / frames:+.1f} ms per frame)"
    )
    # CPU time depends less on what else the machine runs (wall time does: on a shared machine the
    # farm's processes get more of it than the one in-process loop). The farm's workers run PoCL
    # with one thread each, so the 1-thread in-process loop is the like-for-like CPU reference.
    print(
        f"  CPU overhead: {100 * (cpu_ratio - 1):+.1f} % vs in-process ({cores} threads), "
        f"{100 * (cpu_ratio1 - 1):+.1f} % vs in-process (1 thread)"
    )
    print(
        f"  farm CPU: workers {render_cpu:.2f} s (rendering, scene, encode, upload), API + Redis {farm_only:.2f} s"
        f" ({100 * farm_only / ref_cpu:.1f} % of in-process's CPU)"
    )
    last = farms[-1][1]
    print(f"  last run's CPU seconds: {', '.join(f'{name} {c:.2f}' for name, c in last.items())}")
