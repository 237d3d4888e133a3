"""Peak resident memory of a mesh scene's preparation against its device buffers (issue 13's
target: <= 2x on the 1.3M-triangle statue), in-process and on the farm.

``python -m bench.memory [--scene FILE] [--rounds 2] [--skip-farm]`` (default scene: the
1.3M-triangle statue of bench/meshes.py, written to /tmp/clfarm-bench-scenes if missing)
runs each case in a fresh process, the cases interleaved per round, and prints per case
the RSS before the preparation (imports, the OpenCL device), the peak RSS of the process
(the kernel's VmHWM: exact, not sampled), the RSS once the scene is resident, and the peak
over the device buffers (geometry and scene data, `SceneRenderer.device_bytes`):

* ``in-process, builds``: `clfarm render --in-process` the first time: the BVH is built
  and stored in a fresh prepared-BVH folder (`DirectoryBvhShare`);
* ``in-process, fetches``: the second time: the BVH read from that folder;
* ``in-process, twice``: a process that prepares and renders the scene, lets it go and does
  it again (bench.pathtrace's process, whose warm-up render comes first);
* ``farm worker, builds``: a fresh worker of a local farm (private Redis, the API) that
  renders the scene's first job: it builds the BVH and stores it with the API;
* ``farm worker, fetches``: a fresh worker (the first one stopped) on a job of the same
  geometry: it fetches the BVH from the API.

An in-process case prepares the scene (`SceneRenderer`, as `render_frame` does) and renders
one tile on each of two lanes (render_frame's tile resources); a farm worker renders the
whole job (1 spp), its peak read from /proc when the job is done, over the in-process
case's device bytes (the same scene, the same buffers). docs/benchmarks.md ("Memory") has
the figures.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SCENES = Path("/tmp/clfarm-bench-scenes")
MIB = 2**20
IN_PROCESS = ("builds", "fetches", "twice")


def _status_kib(pid: int | str, field: str) -> int:
    """A field of /proc/PID/status in KiB (VmRSS, VmHWM)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise KeyError(field)


def _rss(pid: int | str = "self") -> int:
    return _status_kib(pid, "VmRSS") * 1024


def _peak(pid: int | str = "self") -> int:
    return _status_kib(pid, "VmHWM") * 1024


def default_scene() -> Path:
    path = DEFAULT_SCENES / "statue-1300k-diffuse.json"
    if not path.exists():
        from .meshes import write_bench_scenes

        write_bench_scenes(DEFAULT_SCENES, sizes=(1_300_000,), kinds=("statue",))
    return path


def _one_spp(scene_path: Path) -> dict:
    d = json.loads(scene_path.read_text())
    d["integrator"]["spp"] = 1
    return d


def child(case: str, scene_path: Path, store: Path) -> dict:
    """One in-process case in this (fresh) process: its RSS figures."""
    from service.scene import validate_scene
    from service.scene.tiles import tile_grid
    from worker.assets import AssetSource
    from worker.bvh_sharing import DirectoryBvhShare, SharingStats
    from worker.device import default_device
    from worker.render import SceneRenderer

    scene = validate_scene(_one_spp(scene_path))
    assets = AssetSource(base_dir=scene_path.parent)
    device = default_device()
    share = DirectoryBvhShare(store, 1 << 40) if case != "twice" else None
    base = _rss()
    out: dict = {"device": device.description(), "base": base}
    stats = SharingStats()

    def prepare_and_render() -> None:  # (a function: nothing of the scene outlives it)
        renderer = SceneRenderer(scene, assets, device, bvh_share=share, bvh_stats=stats)
        out["prepared"], out["prepare_peak"] = _rss(), _peak()
        out["device_bytes"] = renderer.device_bytes()
        for lane, tile in zip([renderer, renderer.lane()], tile_grid(scene.film), strict=False):
            lane.render_tile(tile)

    for _ in range(2 if case == "twice" else 1):
        prepare_and_render()
        gc.collect()
        out["released"] = _rss()
    out["peak"], out["fetched"] = _peak(), stats.fetched
    return out


def in_process(case: str, scene_path: Path, store: Path) -> dict:
    cmd = [sys.executable, "-m", "bench.memory", "--child", case, "--scene", str(scene_path), "--store", str(store)]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{case}: {proc.stderr.strip()[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _wait_done(client, job_id: str, timeout: float = 600.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        job = client.job(job_id, tiles=False)
        if job["state"] in ("done", "failed", "cancelled"):
            if job["state"] != "done":
                raise RuntimeError(f"job {job_id} {job['state']}: {job.get('error')}")
            return job
        if time.monotonic() > deadline:
            raise RuntimeError(f"job {job_id} not done after {timeout:.0f} s")
        time.sleep(0.2)


def farm_cases(scene_path: Path, tmp: Path) -> dict[str, dict]:
    """The two farm cases on one local farm: a fresh worker builds, another fresh one fetches."""
    from service.client import FarmClient, prepare_scene
    from service.localfarm import LocalFarm
    from service.settings import Settings

    settings = Settings()
    data = _one_spp(scene_path)
    results: dict[str, dict] = {}
    with LocalFarm(settings, workers=1, data_dir=tmp / "farm", redis_url="") as farm, FarmClient(farm.url, settings.token) as client:
        scene = prepare_scene(data, scene_path.parent, client, settings.limits)
        for case in ("builds", "fetches"):
            worker = farm.workers[-1]
            _wait_done(client, client.submit(scene, no_cache=True)["id"])
            if case == "builds":
                _wait_stored(farm.data / "prepared")  # (its upload, in the background, counts too)
            results[case] = {"peak": _peak(worker.pid), "prepared": _rss(worker.pid)}
            # the next case's worker is a fresh process: nothing resident, the BVH in the API's store
            worker.send_signal(signal.SIGTERM)
            worker.wait(timeout=30)
            if case == "builds":
                farm.add_worker()
    return results


def _wait_stored(folder: Path, timeout: float = 60.0) -> None:
    """Until the first worker's BVH is in the API's store (its upload runs in the background)."""
    deadline = time.monotonic() + timeout
    while not any(p.is_file() and not p.name.startswith(".") for p in folder.glob("*")):
        if time.monotonic() > deadline:
            raise RuntimeError("the first worker stored no prepared BVH")
        time.sleep(0.2)


def _line(label: str, runs: list[dict], device_bytes: int) -> str:
    peaks = [r["peak"] for r in runs]
    ratios = " / ".join(f"{p / device_bytes:.2f}" for p in peaks)
    base = f"{statistics.median(r['base'] for r in runs) / MIB:5.0f}" if all("base" in r for r in runs) else "    -"
    prepared = statistics.median(r["prepared"] for r in runs) / MIB
    return (
        f"{label:<24} {base} {statistics.median(peaks) / MIB:9.0f} {prepared:9.0f} "
        f"{statistics.median(peaks) / device_bytes:9.2f}x   (rounds: {ratios})"
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="peak RSS of a scene's preparation against its device buffers")
    ap.add_argument("--scene", type=Path, help="a clfarm scene file (default: bench/meshes.py's 1.3M-triangle statue)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--skip-farm", action="store_true")
    ap.add_argument("--child", choices=IN_PROCESS)
    ap.add_argument("--store", type=Path)
    args = ap.parse_args(argv)
    scene_path = (args.scene or default_scene()).resolve()
    if args.child:
        print(json.dumps(child(args.child, scene_path, args.store)))
        return
    runs: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory(prefix="clfarm-memory-") as tmp:
        for r in range(args.rounds):
            store = Path(tmp) / f"prepared{r}"
            for case in IN_PROCESS:
                runs.setdefault(f"in-process, {case}", []).append(in_process(case, scene_path, store))
            if not args.skip_farm:
                for case, got in farm_cases(scene_path, Path(tmp) / f"round{r}").items():
                    runs.setdefault(f"farm worker, {case}", []).append(got)
            print(f"round {r + 1} done (load average {' '.join(f'{x:.1f}' for x in os.getloadavg())})", flush=True)
    first = runs["in-process, builds"][0]
    device_bytes = first["device_bytes"]
    print(f"{scene_path.name}: device buffers {device_bytes / MIB:.1f} MiB ({first['device']})")
    print(f"{'case':<24} {'base':>5} {'peak MiB':>9} {'resident':>9} {'peak/dev':>10}")
    for label, got in runs.items():
        print(_line(label, got, device_bytes))
    built = [r for r in runs["in-process, fetches"] if not r["fetched"]]
    if built:
        print(f"warning: {len(built)} 'fetches' run(s) built the BVH (the store was empty)")


if __name__ == "__main__":
    main()
