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
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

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


def _cpu_seconds(pids: list[int]) -> float:
    """User + system CPU seconds of these processes (every thread) so far."""
    import psutil

    total = 0.0
    for pid in pids:
        t = psutil.Process(pid).cpu_times()
        total += t.user + t.system
    return total


def through_farm(scene: dict, workers: int, tmp: Path) -> tuple[float, dict[str, float], dict]:
    """(wall seconds, CPU seconds of the API, workers and Redis, the job) of the sequence on a local farm."""
    from bench.farm import wait_done
    from service.client import FarmClient
    from service.localfarm import LocalFarm
    from service.settings import Settings

    with LocalFarm(Settings(), workers=workers, data_dir=tmp / f"frames{workers}", redis_url="") as farm:
        with FarmClient(farm.url) as client:
            warm = json.loads(json.dumps(scene))
            warm["film"].update(width=32, height=32)
            warm["integrator"]["spp"] = 1
            warm["animation"]["end"] = warm["animation"]["start"] + 1
            warm["shapes"] = warm["shapes"][:-1]  # other geometry: the sequence's BVH is not cached yet
            for _ in range(workers):  # every worker builds its programs once
                wait_done(client, client.submit(warm, no_cache=True)["id"])
            procs = {"API": farm.api, **{f"worker {i}": w for i, w in enumerate(farm.workers)}}
            if farm.redis is not None and farm.redis.proc is not None:
                procs["Redis"] = farm.redis.proc
            pids = {name: p.pid for name, p in procs.items() if p is not None}
            t0, c0 = time.perf_counter(), {name: _cpu_seconds([pid]) for name, pid in pids.items()}
            job = wait_done(client, client.submit(scene, no_cache=True)["id"])
            seconds = time.perf_counter() - t0
            return seconds, {name: _cpu_seconds([pid]) - c0[name] for name, pid in pids.items()}, job


def run(frames: int, size: int, spp: int, tile: int, tmp: Path, workers: int = 2) -> None:
    scene = sequence(frames, size, spp, tile)
    ref = in_process(scene)
    print(f"device: {ref['device']}")
    n_tiles = (-(-size // tile)) ** 2
    print(
        f"fly-through, {frames} frames of {size}x{size} at {spp} spp, tiles {tile}x{tile} ({n_tiles} per frame, {frames * n_tiles} tasks):"
    )
    print(
        f"  in-process, {frames} stills (render + EXR)  {ref['seconds']:8.2f} s   "
        f"{ref['seconds'] / frames:.3f} s/frame   BVH builds {frames}"
    )
    seconds, cpu, job = through_farm(scene, workers, tmp)
    extra = seconds - ref["seconds"]
    print(
        f"  farm, {workers} workers, one sequence job     {seconds:8.2f} s   "
        f"{seconds / frames:.3f} s/frame   BVH builds {job['bvh_builds']}"
        f"   overhead {100 * (seconds / ref['seconds'] - 1):+6.1f} % ({extra:+.2f} s, {1000 * extra / frames:+.1f} ms per frame)"
    )
    print(f"  frames done {job['frames_done']}/{job['frames']}")
    # CPU time does not depend on what else the machine runs (wall time does: on a shared
    # machine the farm's three processes get more of it than the one in-process loop).
    total = sum(cpu.values())
    print(
        f"  CPU seconds: in-process {ref['cpu_seconds']:.2f}, farm {total:.2f} "
        f"({', '.join(f'{name} {c:.2f}' for name, c in cpu.items())}): overhead {100 * (total / ref['cpu_seconds'] - 1):+.1f} %"
    )
