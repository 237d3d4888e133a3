"""The caches that processes share are pruned to their caps (worker/cache_pruning.py): PoCL's cache folder (with
clfarm's program binaries in it) to ``pocl_cache_bytes`` and the worker's asset cache to ``asset_cache_bytes``.

A real farm's worker starts on caches filled past their caps with entries of known ages: the least recently used go,
the more recent and the ones in use stay, and the job it renders equals the in-process render. Several processes
prune one folder at the same moment: exactly the oldest entries go, once, and nothing in use. A bad cap is a clear
error naming its setting.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from farm_fixtures import assert_same_image, farm_factory, tiny_scene  # noqa: F401

from service.scene import validate_scene
from worker.assets import AssetSource
from worker.cache_pruning import IN_USE_SECONDS, LOCK, STAMP, TRASH, pocl_entries
from worker.render import render_frame

TRI_OBJ = "v -0.5 0.2 0.8\nv 0.5 0.2 0.8\nv 0 1.2 0.8\nf 1 2 3\n"
MIB = 2**20
DAY = 24 * 3600.0


def set_age(path: Path, age: float) -> None:
    """``path`` and everything under it last modified and read ``age`` seconds ago."""
    t = time.time() - age
    for p in [*path.rglob("*"), path] if path.is_dir() else [path]:
        os.utime(p, (t, t), follow_symlinks=False)


TINY_PROGRAM = """
import pyopencl as cl
from service.settings import Settings
wanted = Settings().opencl_platform.lower()  # (the platform the farm picks, by its setting)
platform = next(p for p in cl.get_platforms() if wanted in f'{p.name} {p.version} {p.vendor}'.lower())
ctx = cl.Context([platform.get_devices()[0]])
prog = cl.Program(ctx, "__kernel void k(__global float* a) { a[get_global_id(0)] = 1.0f; }").build()
queue = cl.CommandQueue(ctx)
buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, 256)
prog.k(queue, (64,), (64,), buf)
queue.finish()
"""


def pocl_built_entry(cache: Path) -> Path:
    """A program folder as PoCL writes one (bitcode, a kernel's .so, last_accessed): a tiny program built into ``cache``
    by a process of its own (whole files: the worker's start deletes files cut short, worker/pocl_cache_check.py)."""
    before = {e.path for e in pocl_entries(cache)}
    subprocess.run([sys.executable, "-c", TINY_PROGRAM], env={**os.environ, "POCL_CACHE_DIR": str(cache)}, check=True, timeout=300)
    (made,) = [e.path for e in pocl_entries(cache) if e.path not in before and e.path.name[:9] != "tempfile_"]
    return made


def fake_pocl_entry(template: Path, name: str, age: float) -> Path:
    """A copy of the program folder ``template`` under another hash ``name`` (never asked for by any build)."""
    entry = template.parent.parent / name[:2] / name
    shutil.copytree(template, entry)
    set_age(entry, age)
    return entry


def tree_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def test_a_worker_prunes_pocl_and_asset_caches_past_their_caps_and_renders_right(farm_factory, tmp_path):
    # PoCL's cache: this machine's (the programs the job needs, so the worker builds nothing from scratch), all of
    # it used two days ago; fillers older (they go), newer (they fit) and in use (they stay whatever the size).
    shared = Path(os.environ.get("POCL_CACHE_DIR") or Path.home() / ".cache" / "clfarm" / "pocl")
    cache = tmp_path / "pocl"
    if shared.is_dir():
        shutil.copytree(shared, cache, ignore=shutil.ignore_patterns(".clfarm-*", "tempfile_*"), symlinks=True)
    cache.mkdir(exist_ok=True)
    template = pocl_built_entry(cache)
    for item in cache.iterdir():
        set_age(item, 2 * DAY)
    machine, size = tree_bytes(cache), tree_bytes(template)
    old = [fake_pocl_entry(template, f"ZZ{'A' * 30}{i:08d}", 3 * DAY + i) for i in range(5)]
    newer = [fake_pocl_entry(template, f"ZY{'B' * 30}{i:08d}", 1.5 * DAY) for i in range(2)]
    in_use = [fake_pocl_entry(template, f"ZX{'C' * 30}{i:08d}", IN_USE_SECONDS / 6) for i in range(2)]
    for p in cache.glob("tempfile_*"):  # (the tiny program's)
        p.unlink()
    stale_temp, fresh_temp = cache / "tempfile_Old123", cache / "tempfile_New456"  # (PoCL leaves one per process)
    stale_temp.write_bytes(b"")
    fresh_temp.write_bytes(b"")
    set_age(stale_temp, 2 * DAY)
    (cache / f"{TRASH}cut0ff").mkdir()  # a pruning's removal cut short
    (cache / f"{TRASH}cut0ff" / "build.log").write_bytes(bytes(1000))
    cap = machine + 4 * size + size // 2  # the 5 oldest fillers must go for the rest (9 of them) to fit

    # The asset cache: fillers old and newer; the job's mesh is fetched into it.
    assets = tmp_path / "assets"
    old_assets = []
    for i in range(4):
        p = assets / f"{i:02x}" / (f"{i:02x}" + "0" * 62)
        p.parent.mkdir(parents=True)
        p.write_bytes(bytes(MIB))
        set_age(p, 3 * DAY - i)
        old_assets.append(p)
    newer_asset = assets / "ff" / ("f" * 64)
    newer_asset.parent.mkdir()
    newer_asset.write_bytes(bytes(MIB))
    set_age(newer_asset, 2 * DAY)

    farm = farm_factory(
        workers=1,
        lease=30.0,
        asset_cache_dir=str(assets),
        asset_cache_bytes=MIB + MIB // 2,
        pocl_cache_bytes=cap,
        env={"POCL_CACHE_DIR": str(cache)},
    )
    sha = farm.client.upload_asset(TRI_OBJ.encode())
    scene = tiny_scene(width=32, height=16, spp=4)
    scene["shapes"].append({"type": "mesh", "asset": sha, "format": "obj", "material": "red"})
    job = farm.client.submit(scene)
    assert farm.wait_job(job["id"], timeout=300)["state"] == "done"
    farm.client.fetch_image(job["id"], tmp_path / "image.exr")
    reference = render_frame(validate_scene(scene), AssetSource(fetch=lambda h: TRI_OBJ.encode()))[0]
    assert_same_image(tmp_path / "image.exr", reference)

    assert [e.exists() for e in old] == [False] * 5, "the least recently used went"
    assert all(e.is_dir() for e in newer + in_use), "the more recent ones fit the cap"
    assert not stale_temp.exists() and fresh_temp.exists(), "PoCL's leftover temporary file went once an hour old"
    assert not (cache / f"{TRASH}cut0ff").exists(), "the removal cut short was finished"
    assert "removed 6 entries" in (log := farm.log_tail("worker0", 400)) and "to fit pocl_cache_bytes" in log, log
    assert "cut short" not in log, "the copies are whole PoCL entries"

    assert (assets / sha[:2] / sha).is_file(), "the job's asset was fetched into the cache"
    assert [p.exists() for p in old_assets] == [False] * 4 and newer_asset.is_file()

    # A second job of the same scene renders the same from what is left (nothing the worker uses was removed).
    again = farm.client.submit(scene, no_cache=True)
    assert farm.wait_job(again["id"], timeout=300)["state"] == "done"
    farm.client.fetch_image(again["id"], tmp_path / "again.exr")
    assert_same_image(tmp_path / "again.exr", reference)


PRUNER = """
import sys, time
from pathlib import Path
from worker.cache_pruning import pocl_entries, prune
folder, go = Path(sys.argv[1]), Path(sys.argv[2])
while not go.exists():
    time.sleep(0.001)
for p in prune(folder, pocl_entries, int(sys.argv[3]), what="PoCL's cache", setting="pocl_cache_bytes", force=True):
    print(p.name)
"""


def test_processes_pruning_one_folder_at_once_remove_the_oldest_once_and_nothing_in_use(tmp_path):
    cache = tmp_path / "pocl"
    cache.mkdir()
    template = pocl_built_entry(cache)
    names = [f"A{chr(65 + i // 26)}{chr(65 + i % 26)}{'D' * 30}" for i in range(40)]
    entries = [fake_pocl_entry(template, name, 2 * DAY - i * 60) for i, name in enumerate(names)]  # oldest first
    in_use = [fake_pocl_entry(template, f"B{c}{'E' * 31}", 10.0) for c in "AB"]
    shutil.rmtree(template)
    for p in cache.glob("tempfile_*"):
        p.unlink()
    one = tree_bytes(entries[0])
    binaries = cache / "clfarm-programs"
    binaries.mkdir()
    old_binary = binaries / ("0" * 64)
    old_binary.write_bytes(bytes(one))
    set_age(old_binary, 3 * DAY)
    size = sum(e.size for e in pocl_entries(cache))
    cap = size - 20 * one + one // 2  # 20 entries' worth over: the old binary and the 19 oldest program folders go
    go = tmp_path / "go"
    procs = [
        subprocess.Popen([sys.executable, "-c", PRUNER, str(cache), str(go), str(cap)], stdout=subprocess.PIPE, text=True) for _ in range(4)
    ]
    time.sleep(1.0)  # (all four waiting for the file: started at once however slow their imports)
    before = {e.path for e in pocl_entries(cache)}
    # meanwhile PoCL builds a new program into the folder: its files are new, so in use
    builder = subprocess.Popen(
        [sys.executable, "-c", TINY_PROGRAM.replace("1.0f", "2.0f")], env={**os.environ, "POCL_CACHE_DIR": str(cache)}
    )
    go.write_bytes(b"")
    outs = [p.communicate(timeout=120)[0].split() for p in procs]
    assert builder.wait(timeout=300) == 0
    assert all(p.returncode == 0 for p in procs)
    (built,) = [e.path for e in pocl_entries(cache) if e.path not in before and not e.leftover]
    assert (built / "program.bc").is_file() and list(built.rglob("*.so")), "the program built meanwhile is whole"
    removed = [name for out in outs for name in out]
    assert sorted(removed) == sorted([old_binary.name, *names[:19]]), "the oldest, each once"
    assert [e.is_dir() for e in entries] == [False] * 19 + [True] * 21
    assert all(e.is_dir() for e in in_use)
    assert not [p for p in cache.iterdir() if p.name.startswith(TRASH)]
    assert {LOCK, STAMP} <= {p.name for p in cache.iterdir()}

    # Over the cap with only entries in use left: they stay.
    out = subprocess.run([sys.executable, "-c", PRUNER, str(cache), str(go), "1"], capture_output=True, text=True, check=True)
    assert sorted(out.stdout.split()) == sorted(names[19:]) and all(e.is_dir() for e in in_use)


@pytest.mark.parametrize("setting", ["POCL_CACHE_BYTES", "ASSET_CACHE_BYTES"])
def test_a_cap_that_is_no_size_is_refused_naming_its_setting(setting):
    env = {**os.environ, f"CLFARM_{setting}": "0", "CLFARM_URL": "http://127.0.0.1:9", "CLFARM_REDIS_URL": "redis://127.0.0.1:9"}
    out = subprocess.run([sys.executable, "-m", "service.cli", "worker"], capture_output=True, text=True, env=env, timeout=60)
    assert out.returncode != 0
    assert f"CLFARM_{setting}" in out.stdout + out.stderr and "greater than or equal to 1" in out.stdout + out.stderr
