"""An image written onto a disk that fills mid-way: each writer raises naming the reason, and
nothing is left at the target or beside it. A file-size limit (RLIMIT_FSIZE, in a child process:
past it a write fails with EFBIG, as it fails with ENOSPC on a full disk) cuts the writes short.
Real OpenImageIO writers."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from farm_fixtures import REPO

WRITE = """
import json, os, resource, sys
import numpy as np
import OpenImageIO as oiio
from service.imagefiles import write_image
path = sys.argv[1]
px = (np.random.default_rng(1).random((256, 256, 3)) * 255).astype(np.uint8)  # (noise: a ~190 KB PNG)
if sys.argv[2] == "float":
    px = px.astype(np.float32) / 255
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[3]), resource.RLIM_INFINITY))
try:
    write_image(path, oiio.ImageSpec(256, 256, 3, oiio.UINT8 if sys.argv[2] == "byte" else oiio.FLOAT), px)
    result = {"error": None}
except OSError as e:
    result = {"error": str(e)}
result["left"] = sorted(os.listdir(os.path.dirname(path)))
print(json.dumps(result))
"""


def _write(path, kind: str, limit: int) -> dict:
    run = subprocess.run([sys.executable, "-c", WRITE, str(path), kind, str(limit)], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.splitlines()[-1])


@pytest.mark.parametrize("suffix, kind", [(".png", "byte"), (".exr", "float"), (".jpg", "byte"), (".tif", "byte"), (".tif", "float")])
def test_an_image_cut_short_by_a_full_disk_raises_and_leaves_nothing(tmp_path, suffix, kind):
    """Both failed at size - 1 (the EXR at size // 2 was caught already, the PNG was not): OpenImageIO's
    PNG and OpenEXR writers return True from write_image and close() when the last buffered bytes do not
    go out, and the file cut short was renamed into place (a done job's image.exr or preview.png, a
    tile's result, broken for good). The TIFF writer did the same (its error text cannot be trusted: a
    whole write sets one too), and libjpeg's ended the whole process (exit status 1, "Output file write
    error --- out of disk space?", the temporary file left): a JPEG's room is now checked first."""
    target = tmp_path / f"image{suffix}"
    whole = _write(target, kind, 1 << 30)
    assert whole["error"] is None and whole["left"] == [target.name]
    size = target.stat().st_size
    target.unlink()
    for limit in (size // 2, size - 1):
        cut = _write(target, kind, limit)
        assert cut["error"] is not None and cut["error"].startswith(f"cannot write {target}: "), cut
        assert "bytes free on its disk" in cut["error"], cut
        assert cut["left"] == [], cut  # nothing at the target, no temporary beside it


ROUGHNESS = """
import json, os, resource, sys, tempfile
import numpy as np
import OpenImageIO as oiio
from service.importers.mitsuba_maps import sqrt_alpha_exr
from service.imagefiles import image_bytes, write_image
px = (np.random.default_rng(2).random((128, 128, 1)) * 255).astype(np.uint8)
png = image_bytes(lambda p: write_image(p, oiio.ImageSpec(128, 128, 1, oiio.UINT8), px), ".png")
tempfile.tempdir = sys.argv[1]
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]), resource.RLIM_INFINITY))
try:
    exr = sqrt_alpha_exr(png, ".png", raw=True)
    result = {"error": None, "size": len(exr)}
except OSError as e:
    result = {"error": str(e)}
result["left"] = sorted(os.listdir(sys.argv[1]))
print(json.dumps(result))
"""


def test_a_mitsuba_roughness_map_cut_short_by_a_full_disk_raises(tmp_path):
    """The importer's √α map (service/importers/mitsuba_maps.py) is written through service.imagefiles: a
    short EXR (OpenImageIO's writer returning True at its close) is an OSError, not a roughness map taken at
    its word; nothing is left in the temporary folder."""

    def run(limit: int) -> dict:
        out = subprocess.run(
            [sys.executable, "-c", ROUGHNESS, str(tmp_path), str(limit)], capture_output=True, text=True, timeout=60, cwd=REPO
        )
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout.splitlines()[-1])

    whole = run(1 << 30)
    assert whole["error"] is None and whole["left"] == [], whole
    for limit in (whole["size"] // 2, whole["size"] - 1):
        cut = run(limit)
        assert cut["error"] is not None and "bytes free on its disk" in cut["error"], cut
        assert cut["left"] == [], cut
