"""The API's answer to a file it cannot use (service/api/app.py, its OSError handler): "the farm's storage
cannot be used" only for the storage directory's own paths; a file elsewhere (the API's temporary directory,
where an import writes an image to read it) is named for what it is. Real API over HTTP, a chmod'ed folder
(root, whom no mode refuses, gets an immutable folder instead, `chattr +i`: EPERM; skipped where it cannot)."""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from farm_fixtures import farm_factory  # noqa: F401
from gltf_builder import png_bytes

ROOT = os.geteuid() == 0


@contextlib.contextmanager
def refused(folder: Path) -> Iterator[None]:
    """No new file in ``folder`` while inside: mode 0500 (EACCES), or for root the immutable flag (EPERM)."""
    if ROOT:
        subprocess.run(["chattr", "+i", str(folder)], check=True)
    else:
        folder.chmod(0o500)
    try:
        yield
    finally:
        if ROOT:
            subprocess.run(["chattr", "-i", str(folder)], check=True)
        else:
            folder.chmod(0o700)


def _can_refuse(tmp_path: Path) -> bool:
    if not ROOT:
        return True
    probe = tmp_path / "probe"
    probe.mkdir()
    if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(probe)], capture_output=True).returncode != 0:
        return False
    subprocess.run(["chattr", "-i", str(probe)], check=True)
    return True


def test_only_the_storage_dirs_own_paths_say_the_storage_cannot_be_used(farm_factory, tmp_path):  # noqa: F811
    if not _can_refuse(tmp_path):
        pytest.skip("running as root where chattr +i is not available: no folder refuses root")
    api_tmp = tmp_path / "api-tmp"
    api_tmp.mkdir()
    farm = farm_factory(workers=0, env={"TMPDIR": str(api_tmp)})  # (the API takes it as its temporary directory at start)
    http = farm.client.http
    xml = b'<scene version="3.0.0"><emitter type="envmap"><string name="filename" value="sky.png"/></emitter></scene>'
    sha_xml, sha_png = (http.post("/v1/assets", content=data).json()["sha256"] for data in (xml, png_bytes(16, 8, (255, 255, 255))))
    body = {"import": {"format": "mitsuba", "asset": sha_xml, "files": {"sky.png": sha_png}}, "overrides": {"spp": 1}}
    assert http.post("/v1/jobs", json=body).status_code == 201  # the import reads the PNG through a temporary file
    assets = farm.data / "assets"
    with refused(api_tmp):  # the temporary directory: no new file
        r = http.post("/v1/jobs", json=body)
    assert r.status_code == 503, r.text
    detail = r.json()["detail"]
    assert "farm's storage" not in detail, detail
    assert detail.startswith("the API could not use its temporary directory (TMPDIR)"), detail
    assert str(api_tmp) not in r.text, "the server's path is not told"
    with refused(assets):  # the storage's own folder: the storage's message
        r = http.post("/v1/assets", content=b"new bytes the store has no folder for yet")
    assert r.status_code == 503, r.text
    assert r.json()["detail"].startswith("the farm's storage cannot be used: "), r.json()
