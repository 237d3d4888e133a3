"""A worker whose own disk cannot be written (full, read-only, a folder replaced by a file) keeps
rendering: its asset cache and PoCL's cache folder are caches, so it goes on without them, with one
warning, and never charges the job's attempts for its disk. Real worker processes, real PoCL."""

from __future__ import annotations

import errno
import hashlib
import io
import os
import subprocess
import sys
from pathlib import Path

from farm_fixtures import farm_factory, tiny_scene  # noqa: F401

from worker.loop import _own_disk
from worker.pocl_cache_check import bitcode_is_whole, elf_is_whole

REPO = Path(__file__).resolve().parents[1]
FLOOR_OBJ = "v -3 0 -3\nv 3 0 -3\nv 3 0 3\nv -3 0 3\nf 1 3 2\nf 1 4 3\n"

BUILD = """
import numpy as np
from service.settings import Settings
from worker.device import _prepare_environment
_prepare_environment(Settings(pocl_cache_dir=%r))
import os, pyopencl as cl
ctx = cl.create_some_context(interactive=False)
q = cl.CommandQueue(ctx)
p = cl.Program(ctx, "__kernel void k(__global float *a) { a[get_global_id(0)] = 0.5f * get_global_id(0) + 0.25f; }").build()
out = np.zeros(8, np.float32)
buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, out.nbytes)
p.k(q, out.shape, None, buf)
cl.enqueue_copy(q, out, buf)
print(os.environ["POCL_CACHE_DIR"], *out.tolist())
"""


def test_a_pocl_cache_folder_that_is_a_file_falls_back_to_a_temporary_one(tmp_path):
    """PoCL finds "no devices found" when its cache folder cannot be made: the worker could not start
    at all (a crash loop under a supervisor). Now the folder is a fresh temporary one, said once."""
    blocker = tmp_path / "cache"
    blocker.write_text("a file where the cache folder should be")
    env = {k: v for k, v in os.environ.items() if k != "POCL_CACHE_DIR"}
    env["PYTHONPATH"] = str(REPO)
    run = subprocess.run([sys.executable, "-c", BUILD % str(blocker / "pocl")], env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    folder, *values = run.stdout.split()
    assert [float(v) for v in values] == [0.5 * i + 0.25 for i in range(8)]
    assert not folder.startswith(str(blocker)) and Path(folder).is_dir()
    assert run.stderr.count("cannot be used") == 1 and str(blocker / "pocl") in run.stderr, run.stderr


def test_an_asset_cache_that_cannot_be_written_renders_the_job_uncharged(farm_factory, tmp_path):
    """The asset cache's write failed the tile (OSError, charged: a worker with a full disk failed
    every job with assets, attempt after attempt). Now the asset is used from memory, said once."""
    farm = farm_factory(workers=0, lease=2.0)
    blocker = tmp_path / "disk"
    blocker.write_text("a file where the asset cache should be")
    farm.add_worker(CLFARM_ASSET_CACHE_DIR=str(blocker / "assets"))
    farm.wait_workers(1)
    sha = farm.client.upload_asset(FLOOR_OBJ.encode())
    assert sha == hashlib.sha256(FLOOR_OBJ.encode()).hexdigest()
    scene = tiny_scene(width=32, height=16, spp=4, seed=3)
    scene["shapes"][1] = {"type": "mesh", "asset": sha, "format": "obj", "material": "red"}
    jid = farm.client.submit(scene)["id"]
    job = farm.wait_job(jid, timeout=90)
    log = (farm.logs / "worker0.log").read_text()
    assert job["state"] == "done", (job, farm.log_tail("worker0"))
    assert all(t["attempts"] == 1 for t in job["tiles"]), job["tiles"]
    assert log.count("the asset cache") == 1 and "assets are fetched, not kept" in log, log


def test_what_counts_as_the_workers_own_disk(tmp_path):
    """Errors of a full, read-only or size-limited disk (also as the cause of another) release the tile
    uncharged; others (a refused connection is an OSError too) are the task's, and charged."""
    full = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    try:
        try:
            raise full
        except OSError as e:
            raise RuntimeError("the build failed") from e
    except RuntimeError as wrapped:
        assert _own_disk(wrapped)
    assert _own_disk(OSError(errno.EROFS, "Read-only file system")) and _own_disk(OSError(errno.EFBIG, "File too large"))
    assert not _own_disk(ConnectionRefusedError(errno.ECONNREFUSED, "Connection refused"))
    assert not _own_disk(ValueError("a bad scene"))


def _build_in(cache: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "POCL_CACHE_DIR": str(cache)}
    return subprocess.run([sys.executable, "-c", BUILD % str(cache)], env=env, capture_output=True, text=True, timeout=120)


def _elf_check(data: bytes) -> bool:
    return elf_is_whole(data, len(data))


def _bitcode_check(data: bytes) -> bool:
    return bitcode_is_whole(io.BytesIO(data), len(data))


def test_a_pocl_cache_file_cut_short_is_deleted_and_built_again(tmp_path):
    """PoCL takes the files of its cache at their word: a kernel's .so cut short (a full disk, a partial
    copy) made it abort the process at its dlopen, a program.bc cut short failed every kernel
    (INVALID_KERNEL_NAME), on every start again. Now such a file is deleted at the start, with a
    warning naming it, and PoCL builds it again: the kernel's values are the closed form's."""
    expected = [0.5 * i + 0.25 for i in range(8)]
    first = _build_in(tmp_path / "pocl")
    assert first.returncode == 0, first.stderr
    assert [float(v) for v in first.stdout.split()[1:]] == expected
    files = [p for p in (tmp_path / "pocl").rglob("*") if p.name == "program.bc" or p.suffix == ".so"]
    assert {p.suffix for p in files} == {".bc", ".so"}, files
    for path in files:  # the check itself, on PoCL's own files: whole ones kept, every cut found
        whole = path.read_bytes()
        check = _elf_check if path.suffix == ".so" else _bitcode_check
        assert check(whole), path
        for size in sorted({1, 4, 20, 100, len(whole) // 3, len(whole) // 2, len(whole) - 16, len(whole) - 4, len(whole) - 1}):
            assert not check(whole[:size]), (path.name, size, len(whole))
    for cut in files:
        for other in (tmp_path / "pocl").rglob("*"):
            if other.is_file() and other != cut:
                other.unlink()  # (only `cut` is left of the first build, so it is the one PoCL reads)
        whole = cut.read_bytes()
        cut.write_bytes(whole[: len(whole) // 2])
        again = _build_in(tmp_path / "pocl")
        assert again.returncode == 0, (cut.name, again.returncode, again.stderr[-2000:])
        assert [float(v) for v in again.stdout.split()[1:]] == expected
        assert f"PoCL's cache file {cut} was cut short" in again.stderr
        assert len(cut.read_bytes()) == len(whole)  # built and stored again
