"""The API's memory assembling a frame: the sums divided out, the preview encoded and the EXR
interleaved a band of rows at a time (bench/asset_memory.py ``frame`` has the full-size figures).
Each banded path is checked bit for bit against itself run as one band (the whole frame at once)."""

from __future__ import annotations

import numpy as np
import pytest

from service.imaging.assemble import FilmAccumulator
from service.protocol.tile_result import TileResult
from service.scene import validate_scene
from service.scene.tiles import Tile


def accumulator(w: int, h: int, light: bool = False) -> FilmAccumulator:
    scene = validate_scene(
        {
            "name": "f",
            "camera": {"eye": [0, 0, 3], "target": [0, 0, 0], "fov": 40},
            "film": {"width": w, "height": h, "tile_size": 8},
            "integrator": {"type": "path", "spp": 1},
            "materials": {"m": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5]}},
            "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 0.5, "material": "m"}],
            "lights": [{"type": "environment", "radiance": [1, 1, 1]}],
        }
    )
    acc = FilmAccumulator(scene.film)
    rng = np.random.default_rng(7)
    window = Tile(0, 0, 0, w, h)
    sum_w = rng.random((h, w)).astype(np.float32)
    sum_w[rng.random((h, w)) < 0.2] = 0.0  # pixels no sample reached
    count = rng.integers(0, 4, (h, w)).astype(np.float32)
    aov = (rng.random((h, w, 7)) * 2 - 1).astype(np.float32)
    aov[0, 0, 1:4] = 0.0  # a zero normal
    acc.add_base(TileResult(window, window, (rng.random((h, w, 4)) * 3).astype(np.float32), sum_w, aov, count))
    if light:
        acc.light_sum = rng.random((h, w, 3))
    return acc


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return (
        a.shape == b.shape
        and a.dtype == b.dtype
        and bool(np.array_equal(np.ascontiguousarray(a).view(np.uint8), np.ascontiguousarray(b).view(np.uint8)))
    )


@pytest.mark.parametrize("band", [1, 37, 1 << 30])
def test_a_frame_divided_out_by_bands_equals_the_whole_frame_division(monkeypatch, band):
    import service.imaging.assemble as assemble

    for light in (False, True):
        acc = accumulator(23, 11, light)
        whole = acc.image()  # (BAND_PIXELS exceeds the frame: one band)
        # the whole-frame division the bands replaced, spelled out
        ok = acc.sum_w > 0
        want = np.divide(acc.sum_wl, acc.sum_w[..., None], out=np.zeros_like(acc.sum_wl), where=ok[..., None])
        if light:
            want[..., :3] += acc.light_sum
        assert same_bits(whole.rgba, want.astype(np.float32))
        monkeypatch.setattr(assemble, "BAND_PIXELS", band)
        got = acc.image()
        monkeypatch.undo()
        for name in ("rgba", "depth", "normal", "albedo", "coverage", "spp"):
            assert same_bits(getattr(got, name), getattr(whole, name)), name
        norms = np.linalg.norm(got.normal, axis=-1)
        assert np.all(got.normal[0, 0] == 0) and np.all((np.abs(norms - 1) < 1e-5) | (norms == 0))


@pytest.mark.parametrize("band", [1, 40])
def test_a_preview_encoded_by_bands_equals_the_whole_frame_one(monkeypatch, band):
    import service.imaging.preview as preview

    image = accumulator(29, 13).image()
    whole = preview.tonemap(image, 0.5)
    monkeypatch.setattr(preview, "BAND_PIXELS", band)
    got = preview.tonemap(image, 0.5)
    assert same_bits(got, whole)
    # the checker marks the pixels no tile reached, in 8-px squares
    yy, xx = np.nonzero(~image.coverage)
    assert np.all(got[yy, xx, 0] == np.where(((xx // 8) + (yy // 8)) % 2 == 0, 40, 56))


@pytest.mark.parametrize("half", [False, True])
def test_an_exr_written_by_bands_reads_back_as_the_whole_frame(monkeypatch, tmp_path, half):
    import service.imaging.exr as exr

    image = accumulator(21, 37).image()
    exr.write_exr(tmp_path / "whole.exr", image, {}, half=half, spp=image.spp)
    monkeypatch.setattr(exr, "BAND_PIXELS", 1)  # bands of 16 rows: three, the last short
    exr.write_exr(tmp_path / "bands.exr", image, {}, half=half, spp=image.spp)
    got, _ = exr.read_exr(tmp_path / "bands.exr")
    want, _ = exr.read_exr(tmp_path / "whole.exr")
    assert sorted(got) == sorted(want) and len(got) >= 12
    for name in want:
        assert same_bits(got[name], want[name]), name
    assert same_bits(got["Z"].reshape(37, 21), image.depth)


def test_the_api_assembling_a_frame_peaks_near_its_sums_and_image(tmp_path):
    import json
    import subprocess
    import sys

    from farm_fixtures import REPO

    cmd = [sys.executable, "-m", "bench.asset_memory", "--child", "frame", "--folder", str(tmp_path), "--side", "1536"]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, check=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    grew = got["peak"] - got["base"]
    # the float64 sums and the float32 image (153 bytes a pixel: 344 MiB), the EXR and PNG a band at a
    # time, OpenImageIO's import and the tiles' results: measured 1.25x; the whole-frame quotients,
    # preview temporaries and interleaved EXR took 1.72x (and 1.64x at 4096²)
    assert grew < 1.45 * got["device_bytes"], got
