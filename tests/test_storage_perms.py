"""The farm's files are only the farm's to read: 0700 folders, 0600 files (issue 9, item 9).

The storage directory (scenes, tiles, images, uploads), the private Redis's AOF
and config, the logs and a worker's asset cache, after a real job with an
uploaded mesh; and the one atomic-write helper that every one of them uses
(`service.atomicfile`), whatever the umask.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np
import pytest
from farm_fixtures import farm_factory, tiny_scene  # noqa: F401

from service.atomicfile import atomic_path, make_private, write_atomic
from service.imagefiles import write_image

TRI_OBJ = "v -0.5 0.2 0.8\nv 0.5 0.2 0.8\nv 0 1.2 0.8\nf 1 2 3\n"


@pytest.fixture
def open_umask():
    """The umask most machines have (022: files world-readable unless the code says otherwise)."""
    old = os.umask(0o022)
    try:
        yield
    finally:
        os.umask(old)


def not_private(root: Path) -> list[str]:
    bad = []
    for path in [root, *root.rglob("*")]:
        mode = path.lstat().st_mode
        if stat.S_ISLNK(mode):
            continue
        if mode & 0o077:
            bad.append(f"{path.relative_to(root.parent)} {stat.filemode(mode)}")
    return bad


def test_a_farm_keeps_its_storage_redis_logs_and_asset_cache_private(farm_factory, tmp_path, open_umask):
    cache = tmp_path / "worker-cache" / "assets"
    farm = farm_factory(workers=1, lease=30.0, asset_cache_dir=str(cache))
    sha = farm.client.upload_asset(TRI_OBJ.encode())
    scene = tiny_scene(width=32, height=16, spp=4)
    scene["shapes"].append({"type": "mesh", "asset": sha, "format": "obj", "material": "red"})
    job = farm.client.submit(scene)
    assert farm.wait_job(job["id"])["state"] == "done"
    farm.client.fetch_preview(job["id"], tmp_path / "preview.png")
    stored = {p.name for p in farm.data.rglob("*")}
    assert {"scene.json", "image.exr", "preview.png", "0.exr", sha, "api.log", "worker0.log", "redis.conf"} <= stored, stored
    assert any(name.startswith("appendonly") for name in stored), "the AOF is there too"
    assert (cache / sha[:2] / sha).is_file(), "the worker cached the mesh"
    assert not_private(farm.data) == []
    assert not_private(cache.parent) == []


def test_write_atomic_is_private_whatever_the_umask(tmp_path, open_umask):
    target = tmp_path / "a" / "b" / "file.bin"
    write_atomic(target, b"one")
    write_atomic(target, b"two", durable=False)
    assert target.read_bytes() == b"two"
    assert stat.S_IMODE(target.stat().st_mode) == 0o600
    assert stat.S_IMODE((tmp_path / "a").stat().st_mode) == stat.S_IMODE((tmp_path / "a" / "b").stat().st_mode) == 0o700
    assert [p.name for p in target.parent.iterdir()] == ["file.bin"], "no temporary file is left"


def test_atomic_path_renames_only_a_finished_file(tmp_path, open_umask):
    target = tmp_path / "out.txt"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("the writer failed")
    assert list(tmp_path.iterdir()) == [], "neither the target nor the temporary file"
    with atomic_path(target, suffix=".txt") as tmp:
        assert tmp.suffix == ".txt" and tmp.parent == tmp_path
        tmp.write_text("whole")
    assert target.read_text() == "whole" and stat.S_IMODE(target.stat().st_mode) == 0o600


def test_images_are_written_private(tmp_path, open_umask):
    import OpenImageIO as oiio

    path = tmp_path / "img" / "x.exr"
    write_image(path, oiio.ImageSpec(4, 2, 3, oiio.FLOAT), np.ones((2, 4, 3), np.float32))
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and stat.S_IMODE(path.parent.stat().st_mode) == 0o700


def test_a_farm_root_that_exists_is_made_private_but_a_users_folder_is_left_alone(tmp_path, open_umask):
    root = tmp_path / "data"
    root.mkdir(mode=0o755)
    make_private(root)
    assert stat.S_IMODE(root.stat().st_mode) == 0o700
    mine = tmp_path / "mine"
    mine.mkdir(mode=0o755)
    write_atomic(mine / "out.exr", b"x")  # e.g. `clfarm render -o ~/out.exr`: the folder stays the user's
    assert stat.S_IMODE(mine.stat().st_mode) == 0o755
