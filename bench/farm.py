"""The farm's overhead and dispatch rate.

``python -m bench.farm [--spp 16 64] [--size 512] [--tiles 20000] [--tile-sizes 32 64]`` prints:

1. The Cornell box at SIZE×SIZE rendered in-process (`render_frame` and the
   EXR written, as `clfarm render --in-process` does, in a subprocess of its
   own, after a warm-up that pays the program build) vs
   through a local farm (private Redis, the API, 1 and then 2 workers; wall
   time from submit to the final EXR being ready, after a warm-up job):
   overhead % (target ≤ 10 % with 2 workers) and 1 vs 2 workers, for each
   tile size and sample count: the per-tile costs (claim, EXR encode, upload,
   store, complete: a few ms of CPU each, on the cores that render) are fixed,
   so short tiles pay relatively more. The absolute overhead is printed too.
   On a 2-core machine two workers share the same cores (the local farm gives
   each PoCL cores/workers threads), so 2 workers cannot be faster than one;
   the figure shows what the farm's bookkeeping costs.
2. Dispatch through one Redis: TILES tasks enqueued in one submit and
   claimed + completed by 1 and 2 consumer processes running the queue
   protocol's scripts (no rendering, no HTTP): tiles/s (target ≥ 500/s).
3. The same end to end with tiny tiles (4×4 pixels, 1 spp) through the whole
   farm, HTTP uploads and EXR encoding included: tiles/s.

Which PoCL ran is printed first.

``python -m bench.farm --frames 48 [--size 128] [--spp 16]`` runs only the
sequence benchmark instead (`bench.farm_frames`): a 48-frame camera animation
on 2 workers vs its 48 stills rendered in-process, with the BVH builds.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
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
    t0 = time.perf_counter()
    image, seconds = render_frame(scene, AssetSource())
    write_exr(Path(tmp) / "out.exr", image, frame_metadata(scene, seconds, __version__), half=scene.film.half)
    total = time.perf_counter() - t0
print(json.dumps({"seconds": total, "render_seconds": seconds, "device": default_device().description()}))
"""


def in_process(scene: dict) -> dict:
    from service.localfarm import python_env

    out = subprocess.run(
        [sys.executable, "-c", _IN_PROCESS], input=json.dumps(scene), capture_output=True, text=True, env=python_env({}), check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def wait_done(client, job_id: str) -> dict:
    """Until the job ends, from its event stream (polling the job would load the API itself)."""
    for kind, data in client.events(job_id):
        if kind == "state" and data.get("state") in ("done", "failed", "cancelled"):
            break
    job = client.job(job_id)
    if job["state"] != "done":
        raise RuntimeError(f"job {job_id} {job['state']}: {job.get('error')}")
    return job


def through_farm(scene: dict, workers: int, tmp: Path) -> float:
    from service.client import FarmClient
    from service.localfarm import LocalFarm
    from service.settings import Settings

    with LocalFarm(Settings(), workers=workers, data_dir=tmp / f"farm{workers}", redis_url="") as farm:
        with FarmClient(farm.url) as client:
            warm = json.loads(json.dumps(scene))
            warm["film"].update(width=64, height=64)
            warm["integrator"]["spp"] = 1
            for _ in range(workers):  # every worker builds its program once
                wait_done(client, client.submit(warm)["id"])
            t0 = time.perf_counter()
            wait_done(client, client.submit(scene)["id"])
            return time.perf_counter() - t0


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


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=None, help="film edge (default 512; 128 with --frames)")
    ap.add_argument("--spp", type=int, nargs="+", default=None, help="samples per pixel (default 16 64; 16 with --frames)")
    ap.add_argument("--frames", type=int, default=None, help="only the sequence benchmark: this many frames (bench.farm_frames)")
    ap.add_argument("--tiles", type=int, default=20000)
    ap.add_argument("--tiny", type=int, default=128, help="film edge of the tiny-tile end-to-end run")
    ap.add_argument("--tile-sizes", type=int, nargs="+", default=[32, 64])
    args = ap.parse_args(argv)
    if args.frames is not None:
        from bench.farm_frames import run

        with tempfile.TemporaryDirectory(prefix="clfarm-bench-") as t:
            run(args.frames, args.size or 128, (args.spp or [16])[0], args.tile_sizes[0], Path(t))
        return
    args.size = args.size or 512
    args.spp = args.spp or [16, 64]
    with tempfile.TemporaryDirectory(prefix="clfarm-bench-") as t:
        tmp = Path(t)
        # Per-tile costs (claim, EXR encode, upload, store, complete) are paid per tile while
        # the cores are busy rendering, so the overhead depends on the tile count: both shown.
        first = True
        for spp in args.spp:
            for tile in args.tile_sizes:
                scene = cornell(args.size, spp, tile)
                ref = in_process(scene)
                if first:
                    print(f"device: {ref['device']}")
                    first = False
                n_tiles = (-(-args.size // tile)) ** 2
                print(f"cornell box {args.size}x{args.size}, {spp} spp, tiles {tile}x{tile} ({n_tiles} tiles):")
                print(f"  in-process (render + EXR)    {ref['seconds']:8.2f} s   (render_frame {ref['render_seconds']:.2f} s)")
                farm = {w: through_farm(scene, w, tmp / f"s{spp}t{tile}") for w in (1, 2)}
                for w, s in farm.items():
                    extra = s - ref["seconds"]
                    print(
                        f"  farm, {w} worker(s)            {s:8.2f} s   overhead {100 * (s / ref['seconds'] - 1):+6.1f} %"
                        f"  ({extra:+.2f} s, {1000 * extra / n_tiles:+.1f} ms per tile)"
                    )
                print(f"  2 workers vs 1: {farm[1] / farm[2]:.2f}x")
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
