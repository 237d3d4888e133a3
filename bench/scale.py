"""How far one Redis and one or two API instances carry a farm: simulated workers, 1 to 256.

``python -m bench.scale [--workers 1 4 16 64 256] [--apis 1 2] [--tiles 1024] [--seconds 12] [--procs 2] [--tile-size 16]``

A real Redis (the private one `clfarm up` starts, on a unix socket) and the
real API (``python -m service.cli serve`` on 127.0.0.1; with ``--apis 2`` a
second instance on the same Redis and storage folder). The workers are
simulated: threads, spread over ``--procs`` driver processes, that run what a
worker does around a render and nothing else: the real ``Queue.claim``
script, a heartbeat a second, one ``Queue.renew`` per tile (a real worker's
lease thread renews every second while it renders; one per tile is what a
short tile costs), and the real upload route (``PUT
/v1/jobs/{id}/tiles/{n}.exr``) with a tile EXR encoded beforehand, so the
API parses, checks, stores and completes it (and assembles the frame after
the last tile) exactly as it would a rendered one. An idle simulated worker
waits on the doorbell as a real one does. Worker *i* talks to API *i mod N*.

Each level is one job of ``--tiles`` tiles (16×16 unless ``--tile-size``; box filter: no margin)
and runs until the job is done or ``--seconds`` have passed. Printed per
level:

* tiles/s: tiles completed (upload answered) per second of the run;
* API CPU ms/tile: user + system CPU of the API process(es) (from
  /proc/PID/stat) over the run, per tile;
* Redis ops/tile: the calls of every command in INFO commandstats over the
  run, per tile (the largest ones named). Redis counts the commands
  inside a Lua script as commands too, so the EVALSHA column (script runs:
  client round trips of the queue protocol) says how many of them came as
  scripts; and Redis CPU ms/tile (INFO cpu);
* driver CPU ms/tile: what the simulated workers themselves cost (they
  share the machine's cores with the API and Redis: on a small machine this
  is part of what limits tiles/s, and says how much of it is the bench's).

Before the levels, the largest number of workers idles (heartbeat every
second, a claim that finds nothing and a doorbell wait every 2 s, as a real
idle worker does) for ``--seconds``: Redis ops and CPU per worker-second,
the background load a farm of N machines puts on Redis whatever it renders.
After them, the upload route's own steps are timed in process (EXR parse,
store, accumulate), which says how much of the API's CPU per tile is HTTP.
CPU times are the robust figures: tiles/s depends on what else the machine
runs (the load average is printed at the start and the end).

Everything stays on loopback and in a temporary folder; the default run
takes about two minutes. docs/scaling.md has the figures and what they mean.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import pickle
import tempfile
import threading
import time
from pathlib import Path

import httpx

TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU of a process, from /proc (Linux)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


TILE = 16  # --tile-size


def scene(tiles: int) -> dict:
    """A film of about ``tiles`` TILE x TILE tiles (box filter: each tile's region is the tile)."""
    side = max(1, round(tiles**0.5))
    return {
        "name": f"scale {side * side} tiles",
        "camera": {"eye": [0, 0, 3], "target": [0, 0, 0], "fov": 40},
        "film": {"width": TILE * side, "height": TILE * side, "tile_size": TILE, "filter": {"type": "box", "radius": 0.5}},
        "integrator": {"type": "path", "spp": 4, "max_depth": 2, "seed": 0},
        "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1}],
        "lights": [{"type": "environment", "radiance": [1, 1, 1]}],
    }


def tile_exrs(d: dict) -> list[bytes]:
    """Every tile's result EXR, encoded once (constant radiance, the scene's spp samples per pixel)."""
    import numpy as np

    from service.protocol.tile_result import TileResult
    from service.scene import tile_grid, validate_scene
    from service.scene.tiles import splat_region

    s = validate_scene(d)
    spp = s.integrator.spp
    out = []
    for t in tile_grid(s.film):
        r = splat_region(t, s.film)
        res = TileResult(
            tile=t,
            region=r,
            sum_wl=np.full((r.height, r.width, 4), 0.5 * spp, np.float32),
            sum_w=np.full((r.height, r.width), float(spp), np.float32),
            aov_sum=np.zeros((t.height, t.width, 7), np.float32),
            aov_count=np.full((t.height, t.width), float(spp), np.float32),
            samples=t.width * t.height * spp,
            seconds=0.001,
        )
        out.append(res.to_exr_bytes(s.film.width, s.film.height))
    return out


# -- the simulated workers (in driver processes) --------------------------------------------------
def _drive(redis_url: str, urls: list[str], worker_ids: list[int], tiles_file: str, job: str, conn) -> None:
    """Run simulated workers; the start-up (imports, connections) stays outside the measured window.

    Protocol with the parent: send "ready" once every worker is connected; receive the deadline;
    run; send (tiles, errors, CPU seconds, end time); receive "bye"; deregister the workers."""
    from service.protocol.queue import Queue, connect

    exrs = pickle.loads(Path(tiles_file).read_bytes())
    done, errors = [0], []
    lock = threading.Lock()
    go = threading.Event()
    deadline = [0.0]
    # A Redis connection and an HTTP client of its own for each worker, as each worker machine has.
    clients = {i: (Queue(connect(redis_url)), httpx.Client(base_url=urls[i % len(urls)], timeout=60)) for i in worker_ids}
    for queue, http in clients.values():
        queue.ping()
        http.get("/healthz")

    def worker(i: int) -> None:
        wid = f"sim-{job}-{i}"
        queue, http = clients[i]
        beat = 0.0
        go.wait()
        while time.time() < deadline[0]:
            now = time.monotonic()
            if now - beat > 1.0:
                queue.heartbeat(wid, {"host": "bench", "device": "simulated", "job": job})
                beat = now
            task, doorbell = queue.claim(wid)
            if task is None:
                if job and queue.r.hget(f"clfarm:job:{job}", "state") not in ("queued", "running"):
                    return
                # A real idle worker waits min(2 s, lease / 2) on the doorbell between claims.
                queue.wait_for_work(doorbell, min(2.0, max(0.05, deadline[0] - time.time())) if not job else 0.2)
                continue
            queue.renew(wid, task)
            r = http.put(
                f"/v1/jobs/{task.job}/tiles/{task.tile}.exr",
                params={"fence": task.fence, "worker": wid},
                content=exrs[task.tile],
                headers={"content-type": "image/x-exr"},
            )
            with lock:
                if r.status_code == 200:
                    done[0] += 1
                else:
                    errors.append(f"{r.status_code} {r.text[:200]}")

    threads = [threading.Thread(target=worker, args=(i,), daemon=True) for i in worker_ids]
    for t in threads:
        t.start()
    conn.send("ready")
    deadline[0] = conn.recv()
    cpu0 = time.process_time()
    go.set()
    for t in threads:
        t.join(max(0.0, deadline[0] - time.time()) + 30)
    conn.send((done[0], errors[:5], time.process_time() - cpu0, time.time()))
    conn.recv()
    for i, (queue, http) in clients.items():
        queue.deregister(f"sim-{job}-{i}")
        queue.r.close()
        http.close()


def _run_drivers(farm, worker_ids: list[int], n_procs: int, tiles_file: Path, job: str, seconds: float, measure) -> tuple[list, float]:
    """Start the driver processes, wait until they are ready, run ``measure`` around the window.

    ``measure()`` is called at the start and returns a function called at the end; returns the
    drivers' results and the window's length (until the last driver stopped)."""
    ctx = mp.get_context("spawn")
    procs, pipes = [], []
    for k in range(min(n_procs, len(worker_ids))):
        a, b = ctx.Pipe()
        p = ctx.Process(target=_drive, args=(farm.redis_url, farm.urls, worker_ids[k::n_procs], str(tiles_file), job, b), daemon=True)
        p.start()
        procs.append(p)
        pipes.append(a)
    for a in pipes:
        assert a.recv() == "ready"
    finish = measure()
    t0 = time.time()
    for a in pipes:
        a.send(t0 + seconds)
    results = [a.recv() for a in pipes]
    wall = max(r[3] for r in results) - t0
    finish()
    for a in pipes:
        a.send("bye")
    for p in procs:
        p.join(30)
    return results, wall


# -- one level ----------------------------------------------------------------------------------
def commandstats(r) -> dict[str, int]:
    return {k.removeprefix("cmdstat_"): int(v["calls"]) for k, v in r.info("commandstats").items()}


def redis_cpu(r) -> float:
    info = r.info("cpu")
    return float(info["used_cpu_user"]) + float(info["used_cpu_sys"])


def run_level(farm, api_pids: list[int], n_workers: int, n_procs: int, tiles: int, seconds: float, tmp: Path) -> dict:
    from service.client import FarmClient

    d = scene(tiles)
    tiles_file = tmp / f"tiles-{tiles}.pickle"
    if not tiles_file.exists():
        tiles_file.write_bytes(pickle.dumps(tile_exrs(d)))
    with FarmClient(farm.urls[0]) as client:
        job = client.submit(d, no_cache=True)["id"]
    r = farm.queue_redis
    at: dict = {}

    def measure():
        at.update(ops0=commandstats(r), rcpu0=redis_cpu(r), api0=sum(cpu_seconds(p) for p in api_pids))

        def finish():
            at.update(ops1=commandstats(r), rcpu1=redis_cpu(r), api1=sum(cpu_seconds(p) for p in api_pids))

        return finish

    results, wall = _run_drivers(farm, list(range(n_workers)), n_procs, tiles_file, job, seconds, measure)
    state = r.hget(f"clfarm:job:{job}", "state")
    if state in ("queued", "running"):
        with FarmClient(farm.urls[0]) as client:
            client.cancel(job)
    n = sum(x[0] for x in results)
    per = max(n, 1)
    ops0, ops1 = at["ops0"], at["ops1"]
    deltas = {k: v - ops0.get(k, 0) for k, v in ops1.items() if k != "info"}
    deltas = {k: v for k, v in deltas.items() if v > 0}
    top = sorted(deltas.items(), key=lambda kv: -kv[1])[:4]
    return {
        "tiles": n,
        "job_state": state,
        "seconds": wall,
        "tiles_per_s": n / wall,
        "api_cpu_ms": 1000 * (at["api1"] - at["api0"]) / per,
        "api_cpu_util": (at["api1"] - at["api0"]) / wall,
        "redis_ops": sum(deltas.values()) / per,
        "redis_scripts": (deltas.get("evalsha", 0) + deltas.get("eval", 0)) / per,
        "redis_top": ", ".join(f"{k} {v / per:.1f}" for k, v in top),
        "redis_cpu_ms": 1000 * (at["rcpu1"] - at["rcpu0"]) / per,
        "driver_cpu_ms": 1000 * sum(x[2] for x in results) / per,
        "errors": [e for x in results for e in x[1]],
    }


def idle_cost(farm, n_workers: int, n_procs: int, seconds: float, tmp: Path) -> str:
    """What idle workers cost Redis: heartbeats, claims that find nothing, doorbell waits."""
    tiles_file = tmp / "none.pickle"
    tiles_file.write_bytes(pickle.dumps([]))
    r = farm.queue_redis
    at: dict = {}

    def measure():
        at.update(ops0=commandstats(r), cpu0=redis_cpu(r))
        return lambda: at.update(ops1=commandstats(r), cpu1=redis_cpu(r))

    _, wall = _run_drivers(farm, list(range(n_workers)), n_procs, tiles_file, "", seconds, measure)
    ops = sum(v - at["ops0"].get(k, 0) for k, v in at["ops1"].items() if k != "info")
    scripts = at["ops1"].get("evalsha", 0) - at["ops0"].get("evalsha", 0)
    ws = n_workers * wall
    return (
        f"{n_workers} idle workers for {wall:.1f} s: per worker-second Redis ran {scripts / ws:.2f} scripts,"
        f" {ops / ws:.1f} commands, {1000 * (at['cpu1'] - at['cpu0']) / ws:.3f} ms CPU"
    )


def breakdown(tiles: int, tmp: Path) -> str:
    """CPU ms per tile of the upload route's own steps, run in this process without HTTP or Redis."""
    from service.imaging.assemble import FilmAccumulator
    from service.protocol.tile_result import TileResult
    from service.scene import validate_scene
    from service.storage import Storage

    d = scene(tiles)
    film = validate_scene(d).film
    exrs = tile_exrs(d)
    storage = Storage(tmp / "breakdown")
    acc = FilmAccumulator(film)
    steps = {"parse the EXR (TileResult.from_exr_bytes)": 0.0, "store it (Storage.put_tile)": 0.0, "add it to the film": 0.0}
    names = list(steps)
    for n, data in enumerate(exrs):
        t0 = time.process_time()
        res = TileResult.from_exr_bytes(data)
        t1 = time.process_time()
        storage.put_tile("bench00scale", n, data)
        t2 = time.process_time()
        acc.add(res)
        t3 = time.process_time()
        for k, dt in zip(names, (t1 - t0, t2 - t1, t3 - t2), strict=True):
            steps[k] += dt
    t0 = time.process_time()
    acc.image()
    steps["divide the film out once the job is done"] = time.process_time() - t0
    return "; ".join(f"{k} {1000 * v / len(exrs):.3f}" for k, v in steps.items())


class Farm:
    """A private Redis, one or two APIs on one storage folder; no workers."""

    def __init__(self, tmp: Path, apis: int):
        from service.localfarm import LocalFarm
        from service.protocol.queue import connect
        from service.settings import Settings

        self.local = LocalFarm(Settings(), workers=0, data_dir=tmp / "data", redis_url="")
        self.local.start()
        self.redis_url = self.local.redis_url
        self.urls = [self.local.url]
        self.procs = [self.local.api]
        for k in range(1, apis):
            from service.localfarm import free_port

            port = free_port()
            url = f"http://127.0.0.1:{port}"
            proc = self.local._spawn(f"api{k}", ["serve", "--host", "127.0.0.1", "--port", str(port)], self.local.env(CLFARM_URL=url))
            _wait_ready(url, proc)
            self.urls.append(url)
            self.procs.append(proc)
        self.queue_redis = connect(self.redis_url)

    def stop(self) -> None:
        for p in self.procs[1:]:
            self.local._terminate(p, 10)
        self.local.stop()


def _wait_ready(url: str, proc, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise RuntimeError(f"the API at {url} exited with {proc.returncode}")
        try:
            if httpx.get(url + "/readyz", timeout=2).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.05)
    raise RuntimeError(f"the API at {url} did not become ready")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 4, 16, 64, 256])
    ap.add_argument("--apis", type=int, nargs="+", default=[1, 2], help="API instances (one Redis, one storage folder)")
    ap.add_argument("--tiles", type=int, default=1024, help="tiles per level's job")
    ap.add_argument("--seconds", type=float, default=12.0, help="longest run of one level")
    ap.add_argument("--procs", type=int, default=2, help="driver processes the simulated workers' threads are spread over")
    ap.add_argument("--tile-size", type=int, default=16, help="tile edge in pixels (the API's per-tile work grows with the bytes)")
    args = ap.parse_args()
    global TILE
    TILE = args.tile_size
    print(
        f"bench.scale: {os.cpu_count()} CPUs here, load average {os.getloadavg()[0]:.1f}; "
        f"tiles of {TILE}x{TILE} px ({len(tile_exrs(scene(1))[0]) / 1024:.0f} KiB as EXR), {args.tiles} per job,"
        f" at most {args.seconds:.0f} s a level"
    )
    header = (
        "| APIs | workers | tiles/s | API CPU ms/tile | API CPU use | Redis ops/tile | of which EVALSHA | Redis CPU ms/tile"
        " | driver CPU ms/tile | largest Redis commands (calls/tile) |"
    )
    rows = []
    for apis in args.apis:
        with tempfile.TemporaryDirectory(prefix="clfarm-scale-") as tmp:
            farm = Farm(Path(tmp), apis)
            pids = [p.pid for p in farm.procs]
            try:
                # Warm-up: the API's first upload imports OpenImageIO, the first assembly builds its pools.
                run_level(farm, pids, 2, 1, 16, args.seconds, Path(tmp))
                if apis == args.apis[0]:
                    print(idle_cost(farm, max(args.workers), args.procs, args.seconds, Path(tmp)), flush=True)
                for n in args.workers:
                    res = run_level(farm, pids, n, args.procs, args.tiles, args.seconds, Path(tmp))
                    row = (
                        f"| {apis} | {n} | {res['tiles_per_s']:.0f} | {res['api_cpu_ms']:.2f} | {100 * res['api_cpu_util']:.0f} %"
                        f" | {res['redis_ops']:.1f} | {res['redis_scripts']:.1f} | {res['redis_cpu_ms']:.2f}"
                        f" | {res['driver_cpu_ms']:.2f} | {res['redis_top']} |"
                    )
                    rows.append(row)
                    print(row if len(rows) > 1 else header + "\n|" + "---|" * 10 + "\n" + row, flush=True)
                    if res["errors"]:
                        print(f"  ({len(res['errors'])}+ uploads refused, e.g. {res['errors'][0]})")
                    if res["job_state"] not in ("done", "assembling"):
                        print(f"  (job {res['job_state']} at the time limit: {res['tiles']} of {args.tiles} tiles)")
            finally:
                farm.stop()
    with tempfile.TemporaryDirectory(prefix="clfarm-scale-") as tmp:
        print(f"load average at the end {os.getloadavg()[0]:.1f}")
        print(f"\nthe upload route's own steps, CPU ms/tile (in process, no HTTP, no Redis): {breakdown(args.tiles, Path(tmp))}")


if __name__ == "__main__":
    main()
