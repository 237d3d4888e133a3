"""The farm's overhead, scaling and dispatch rate (docs/farm-overhead.md).

``python -m bench.farm [--spp 16 64] [--size 512] [--tile-sizes 16 64] [--repeat 3]
[--only overhead scaling dispatch]`` prints:

1. overhead: the Cornell box at SIZE×SIZE rendered in-process (`render_frame` and
   the EXR written, as `clfarm render --in-process` does, in a subprocess of its
   own, after a warm-up that pays the program build) vs as a job on two local
   farms that stay up for the whole run (private Redis, the API; 1 worker with
   all the cores' PoCL threads, and 2 workers of cores/2 threads each; wall time
   from submit to the job done, its EXR written), for each tile size and sample
   count, REPEAT times interleaved (in-process, 1 worker, 2 workers, ...):
   medians of the wall times, the overhead (median of each run's ratio to the
   in-process run before it; target <= 5 % at 64 spp and 64-px tiles, <= 25 % at
   16-px tiles) and the CPU seconds of both sides (the in-process process; the
   farm's API, workers and Redis), which a shared machine skews far less than
   wall time. The per-tile costs (claim, encode, upload, check, store,
   complete) are fixed, so small tiles pay relatively more.
2. scaling: one worker of 1 PoCL thread vs two workers of 1 thread each on the
   same job (64-px tiles, ``--scaling-spp``), interleaved: the speed-up (target
   >= 1.8x) and the CPU seconds.
3. dispatch through one Redis: TILES tasks enqueued in one submit and
   claimed + completed by 1 and 2 consumer processes running the queue
   protocol's scripts (no rendering, no HTTP): tiles/s (target ≥ 500/s); and the
   same end to end with tiny tiles (4×4 pixels, 1 spp) through the whole farm,
   HTTP uploads and EXR encoding included: tiles/s.

Which PoCL ran is printed first.

``python -m bench.farm --frames 48 [--size 128] [--spp 16] [--tile-sizes 32]`` runs only the
sequence benchmark instead (`bench.farm_frames`): a 48-frame camera animation
on 2 workers vs its 48 stills rendered in-process, with the BVH builds.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORNELL = ROOT / "examples" / "cornell-box.json"


def cornell(size: int, spp: int, tile: int = 32) -> dict:
    scene = json.loads(CORNELL.read_text())
    scene["film"].update(width=size, height=size, tile_size=tile)
    scene["integrator"]["spp"] = spp
    return scene


# What `clfarm render --in-process` does: render every tile, assemble, write the EXR
# (the farm's time runs until its EXR is written too).
_IN_PROCESS = r"""
import json, sys, tempfile, time
from pathlib import Path
from service import __version__
from service.imaging.exr import frame_metadata, write_exr
from service.scene import validate_scene
from worker.assets import AssetSource
from worker.device import default_device
from worker.render import render_frame
scene = validate_scene(json.loads(sys.stdin.read()))
warm = scene.model_copy(update={"film": scene.film.model_copy(update={"width": 32, "height": 32})})
render_frame(warm, AssetSource())
with tempfile.TemporaryDirectory() as tmp:
    t0, c0 = time.perf_counter(), time.process_time()
    image, seconds = render_frame(scene, AssetSource())
    write_exr(Path(tmp) / "out.exr", image, frame_metadata(scene, seconds, __version__), half=scene.film.half)
    total, cpu = time.perf_counter() - t0, time.process_time() - c0
print(json.dumps({"seconds": total, "cpu_seconds": cpu, "render_seconds": seconds, "device": default_device().description()}))
"""


def in_process(scene: dict, threads: int | None = None) -> dict:
    """`clfarm render --in-process` of the scene in a subprocess (PoCL limited to ``threads`` threads)."""
    from service.localfarm import python_env

    env = python_env({"POCL_MAX_PTHREAD_COUNT": str(threads)} if threads else {})
    out = subprocess.run([sys.executable, "-c", _IN_PROCESS], input=json.dumps(scene), capture_output=True, text=True, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def wait_done(client, job_id: str) -> dict:
    """Until the job ends, from its event stream (polling the job would load the API itself)."""
    for kind, data in client.events(job_id):
        if kind == "state" and data.get("state") in ("done", "failed", "cancelled"):
            break
    job = client.job(job_id, tiles=False)
    if job["state"] != "done":
        raise RuntimeError(f"job {job_id} {job['state']}: {job.get('error')}")
    return job


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process (every thread) so far."""
    import psutil

    t = psutil.Process(pid).cpu_times()
    return t.user + t.system


class BenchFarm:
    """A local farm (private Redis, the API, N workers of ``threads`` PoCL threads each), warmed up,
    that renders scenes one job at a time: `render` gives the wall and CPU seconds of one job."""

    def __init__(self, workers: int, tmp: Path, threads: int | None = None):
        self.workers, self.tmp, self.threads = workers, tmp, threads

    def __enter__(self) -> BenchFarm:
        import os

        from service.client import FarmClient
        from service.localfarm import LocalFarm
        from service.settings import Settings

        # LocalFarm gives each worker cores/N PoCL threads unless the environment says otherwise.
        saved = os.environ.get("POCL_MAX_PTHREAD_COUNT")
        if self.threads:
            os.environ["POCL_MAX_PTHREAD_COUNT"] = str(self.threads)
        try:
            name = f"farm{self.workers}x{self.threads or 0}"
            self.farm = LocalFarm(Settings(), workers=self.workers, data_dir=self.tmp / name, redis_url="").__enter__()
        finally:
            if saved is None:
                os.environ.pop("POCL_MAX_PTHREAD_COUNT", None)
            else:
                os.environ["POCL_MAX_PTHREAD_COUNT"] = saved
        self.client = FarmClient(self.farm.url).__enter__()
        procs = {"API": self.farm.api, **{f"worker {i}": w for i, w in enumerate(self.farm.workers)}}
        if self.farm.redis is not None and self.farm.redis.proc is not None:
            procs["Redis"] = self.farm.redis.proc
        self.pids = {name: p.pid for name, p in procs.items() if p is not None}
        return self

    def warm(self, scene: dict) -> None:
        """Every worker builds its program once (a small job per worker)."""
        warm = json.loads(json.dumps(scene))
        warm["film"].update(width=64, height=64)
        warm["integrator"]["spp"] = 1
        for _ in range(self.workers):
            wait_done(self.client, self.client.submit(warm, no_cache=True)["id"])

    def render(self, scene: dict) -> tuple[float, dict[str, float]]:
        """(wall seconds from submit to the job done, CPU seconds of each farm process meanwhile)."""
        c0 = {name: cpu_seconds(pid) for name, pid in self.pids.items()}
        t0 = time.perf_counter()
        wait_done(self.client, self.client.submit(scene, no_cache=True)["id"])
        seconds = time.perf_counter() - t0
        return seconds, {name: cpu_seconds(pid) - c0[name] for name, pid in self.pids.items()}

    def __exit__(self, *exc) -> None:
        self.client.__exit__(*exc)
        self.farm.__exit__(*exc)


def through_farm(scene: dict, workers: int, tmp: Path, threads: int | None = None) -> float:
    """Wall seconds of one job on a fresh local farm, after a warm-up job per worker."""
    with BenchFarm(workers, tmp, threads) as farm:
        farm.warm(scene)
        return farm.render(scene)[0]


def _consumer(url: str, name: str, total: int, out) -> None:
    from service.protocol.queue import Queue, connect

    q = Queue(connect(url))
    n = 0
    while True:
        task, _ = q.claim(name)
        if task is None:
            break
        q.complete(task.job, task.tile, task.fence, name, 0.001)
        n += 1
    out.put(n)


def dispatch(tiles: int, consumers: int, tmp: Path) -> float:
    from service.protocol.queue import Queue, connect
    from service.redis_server import PrivateRedis

    server = PrivateRedis(tmp / f"dispatch{consumers}").start()
    try:
        q = Queue(connect(server.url))
        fields = {"name": "bench", "scene_sha256": "-", "width": 1, "height": 1, "spp": 1, "tile_size": 4}
        ctx = mp.get_context("spawn")
        out = ctx.Queue()
        t0 = time.perf_counter()
        q.submit("bench0", priority=50, tiles=tiles, fields=fields)
        procs = [ctx.Process(target=_consumer, args=(server.url, f"c{i}", tiles, out)) for i in range(consumers)]
        for p in procs:
            p.start()
        done = sum(out.get() for _ in procs)
        seconds = time.perf_counter() - t0
        for p in procs:
            p.join()
        assert done == tiles and q.get_job("bench0", tiles=False).counts.done == tiles
        return tiles / seconds
    finally:
        server.stop()


def _median(values: list[float]) -> float:
    return statistics.median(values)


def overhead(args, tmp: Path) -> None:
    """In-process vs 1 and 2 workers for each sample count and tile size, interleaved (A B C A B C ...)."""
    first = True
    with BenchFarm(1, tmp) as one, BenchFarm(2, tmp) as two:
        one.warm(cornell(64, 1)), two.warm(cornell(64, 1))
        for spp in args.spp:
            for tile in args.tile_sizes:
                scene = cornell(args.size, spp, tile)
                runs: dict[str, list[tuple[float, float]]] = {"in": [], "1": [], "2": []}
                for _ in range(args.repeat):
                    ref = in_process(scene)
                    runs["in"].append((ref["seconds"], ref["cpu_seconds"]))
                    for key, farm in (("1", one), ("2", two)):
                        wall, cpu = farm.render(scene)
                        runs[key].append((wall, sum(cpu.values())))
                if first:
                    print(f"device: {ref['device']}")
                    first = False
                n_tiles = (-(-args.size // tile)) ** 2
                ref_wall = _median([w for w, _ in runs["in"]])
                ref_cpu = _median([c for _, c in runs["in"]])
                print(f"cornell box {args.size}x{args.size}, {spp} spp, tiles {tile}x{tile} ({n_tiles} tiles), median of {args.repeat}:")
                print(f"  in-process (render + EXR)    {ref_wall:8.2f} s   CPU {ref_cpu:7.2f} s")
                for key in ("1", "2"):
                    wall = _median([w for w, _ in runs[key]])
                    cpu = _median([c for _, c in runs[key]])
                    # each run's ratio against the in-process run just before it (interleaved)
                    ratio = _median([w / r for (w, _), (r, _) in zip(runs[key], runs["in"], strict=True)])
                    cpu_ratio = _median([c / r for (_, c), (_, r) in zip(runs[key], runs["in"], strict=True)])
                    print(
                        f"  farm, {key} worker(s)            {wall:8.2f} s   overhead {100 * (ratio - 1):+6.1f} %"
                        f"  ({1000 * (wall - ref_wall) / n_tiles:+.1f} ms per tile)   CPU {cpu:7.2f} s ({100 * (cpu_ratio - 1):+.1f} %)"
                    )


def scaling(args, tmp: Path) -> None:
    """One worker of 1 PoCL thread vs two of 1 thread each (the target: >= 1.8x), interleaved."""
    spp, tile = args.scaling_spp, max(args.tile_sizes)
    scene = cornell(args.size, spp, tile)
    with BenchFarm(1, tmp, threads=1) as one, BenchFarm(2, tmp, threads=1) as two:
        one.warm(cornell(64, 1)), two.warm(cornell(64, 1))
        speedups, walls1, walls2, cpus1, cpus2 = [], [], [], [], []
        for _ in range(args.repeat):
            w1, c1 = one.render(scene)
            w2, c2 = two.render(scene)
            speedups.append(w1 / w2)
            walls1.append(w1), walls2.append(w2), cpus1.append(sum(c1.values())), cpus2.append(sum(c2.values()))
    print(
        f"scaling, cornell box {args.size}x{args.size}, {spp} spp, tiles {tile}x{tile}, 1 PoCL thread per worker, median of {args.repeat}:"
    )
    print(f"  1 worker                     {_median(walls1):8.2f} s   CPU {_median(cpus1):7.2f} s")
    print(f"  2 workers                    {_median(walls2):8.2f} s   CPU {_median(cpus2):7.2f} s")
    print(f"  2 workers vs 1: {_median(speedups):.2f}x (target >= 1.8x; runs {', '.join(f'{x:.2f}' for x in speedups)})")


def upload_costs(tile: int, size: int, tmp: Path, batch: int = 1) -> None:
    """CPU milliseconds per tile of the farm's path without rendering: a worker-like loop (claim,
    encode a tile EXR, upload it, ``batch`` tiles per request as `upload_batch_tiles` does)
    against the real API and Redis, every tile of one job."""
    import numpy as np

    from service.localfarm import LocalFarm
    from service.protocol.queue import Queue, connect
    from service.protocol.tile_result import TileResult
    from service.scene import tile_grid, validate_scene
    from service.scene.tiles import splat_region
    from service.settings import Settings
    from worker.api_client import ApiClient

    raw = cornell(size, 4, tile)
    scene = validate_scene(raw)
    grid = tile_grid(scene.film)
    with LocalFarm(Settings(), workers=0, data_dir=tmp / f"uploads{tile}x{batch}", redis_url="") as farm:
        from service.client import FarmClient

        with FarmClient(farm.url) as client:
            client.submit(raw, no_cache=True)
        assert farm.redis is not None and farm.redis.proc is not None and farm.api is not None
        queue, api = Queue(connect(farm.redis.url)), ApiClient(farm.url, None, tmp / "asset-cache")
        queue.heartbeat("bench-worker", {"host": "bench"})
        spent = {"claim": 0.0, "encode": 0.0, "upload": 0.0}
        api0, redis0 = cpu_seconds(farm.api.pid), cpu_seconds(farm.redis.proc.pid)
        n = 0
        held: list = []  # (task, exr) waiting for their batch
        while True:
            c = time.process_time()
            task, _, _ = queue.claim_for("bench-worker", held=[t for t, _ in held])
            spent["claim"] += time.process_time() - c
            if task is None:
                break
            t = grid[task.tile]
            region = splat_region(t, scene.film)
            rh, rw = region.height, region.width
            result = TileResult(
                t, region, np.full((rh, rw, 4), 0.5, np.float32), np.ones((rh, rw), np.float32),
                np.zeros((t.height, t.width, 7), np.float32), np.full((t.height, t.width), 4, np.float32),
                samples=t.pixels * 4, seconds=0.01,
            )  # fmt: skip
            result.sample_range = task.samples or (0, 4)
            c = time.process_time()
            exr = result.to_exr_bytes(size, size)
            spent["encode"] += time.process_time() - c
            held.append((task, exr))
            n += 1
            if len(held) >= batch:
                c = time.process_time()
                _upload(api, held)
                spent["upload"] += time.process_time() - c
                held = []
        if held:
            c = time.process_time()
            _upload(api, held)
            spent["upload"] += time.process_time() - c
        time.sleep(0.5)  # the last completion's assembly
        api_ms, redis_ms = (1000 * (cpu_seconds(p) - c0) / n for p, c0 in ((farm.api.pid, api0), (farm.redis.proc.pid, redis0)))
        api.close()
    worker = ", ".join(f"{k} {1000 * v / n:.2f}" for k, v in spent.items())
    print(f"  {tile}x{tile} tiles ({n}, {len(exr)} B EXR), {batch} per upload: worker {worker}; API {api_ms:.2f}; Redis {redis_ms:.2f}")


def _upload(api, held: list) -> None:
    """One request for the tiles held: the single-tile PUT for one, the tile batch for more."""
    if len(held) == 1:
        task, exr = held[0]
        api.upload_tile(task.job, task.tile, task.fence, "bench-worker", exr, keep_trying=lambda: True)
        return
    outcomes = api.upload_tiles(held[0][0].job, "bench-worker", [(t.tile, t.fence, exr) for t, exr in held], lambda: True)
    assert all(o["status"] != "refused" for o in outcomes), outcomes


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=None, help="film edge (default 512; 128 with --frames)")
    ap.add_argument("--spp", type=int, nargs="+", default=None, help="samples per pixel (default 16 64; 16 with --frames)")
    ap.add_argument("--frames", type=int, default=None, help="only the sequence benchmark: this many frames (bench.farm_frames)")
    ap.add_argument("--tiles", type=int, default=20000)
    ap.add_argument("--tiny", type=int, default=128, help="film edge of the tiny-tile end-to-end run")
    ap.add_argument("--tile-sizes", type=int, nargs="+", default=None, help="tile edges (default 16 64; 32 with --frames)")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved runs of each measurement (medians printed)")
    ap.add_argument("--upload-batch", type=int, default=8, help="tiles per upload of the uploads line (besides 1)")
    ap.add_argument("--scaling-spp", type=int, default=64, help="samples per pixel of the 1-thread scaling line")
    ap.add_argument(
        "--only",
        choices=("overhead", "scaling", "uploads", "dispatch"),
        nargs="+",
        default=("overhead", "scaling", "uploads", "dispatch"),
        help="which parts to run",
    )
    args = ap.parse_args(argv)
    if args.frames is not None:
        from bench.farm_frames import run

        with tempfile.TemporaryDirectory(prefix="clfarm-bench-") as t:
            run(args.frames, args.size or 128, (args.spp or [16])[0], (args.tile_sizes or [32])[0], Path(t), repeat=args.repeat)
        return
    args.size = args.size or 512
    args.spp = args.spp or [16, 64]
    args.tile_sizes = args.tile_sizes or [16, 64]
    with tempfile.TemporaryDirectory(prefix="clfarm-bench-") as t:
        tmp = Path(t)
        # Per-tile costs (claim, EXR encode, upload, store, complete) are paid per tile while
        # the cores are busy rendering, so the overhead depends on the tile count: both shown.
        if "overhead" in args.only:
            overhead(args, tmp)
        if "scaling" in args.only:
            scaling(args, tmp)
        if "uploads" in args.only:
            print("per-tile CPU ms of claim, encode and upload, no render (a worker-like loop; the API and Redis processes):")
            for tile in args.tile_sizes:
                for batch in sorted({1, args.upload_batch}):
                    upload_costs(tile, args.size, tmp, batch)
        if "dispatch" in args.only:
            print(f"dispatch through one Redis ({args.tiles} tasks, claim + complete scripts, no render):")
            for c in (1, 2):
                print(f"  {c} consumer(s)                {dispatch(args.tiles, c, tmp):8.0f} tiles/s")
            tiny = cornell(args.tiny, 1, tile=4)
            tiny["integrator"]["max_depth"] = 2
            n = (args.tiny // 4) ** 2
            s = through_farm(tiny, 2, tmp)
            print(f"end to end, {n} tiles of 4x4 at 1 spp, 2 workers (HTTP + EXR per tile): {n / s:8.0f} tiles/s")


if __name__ == "__main__":
    main()
