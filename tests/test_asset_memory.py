"""A worker's memory on large textures and volume grids: decoded, mip-mapped and converted a band at
a time straight into the arrays the device reads (bench/asset_memory.py has the full-size figures).

The banded paths are checked bit for bit against the whole-image computations they replaced, and
the peak RSS increment of a child process preparing a mid-size texture or grid is bounded by the
bytes of its device arrays."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from farm_fixtures import REPO

from service.scene.volume import Volume


def whole_image_mip_levels(image: np.ndarray) -> list[np.ndarray]:
    """The mip pyramid computed whole-image (the code the banded `fill_levels` replaced)."""
    levels = [np.asarray(image, np.float32)]
    while levels[-1].shape[0] > 1 or levels[-1].shape[1] > 1:
        a = levels[-1].astype(np.float64)
        if a.shape[0] > 1 and a.shape[0] % 2:
            a = np.concatenate([a, a[-1:]], axis=0)
        if a.shape[1] > 1 and a.shape[1] % 2:
            a = np.concatenate([a, a[:, -1:]], axis=1)
        h, w = max(1, a.shape[0] // 2), max(1, a.shape[1] // 2)
        a = a.reshape(h, a.shape[0] // h, w, a.shape[1] // w, 3).mean(axis=(1, 3))
        levels.append(a.astype(np.float32))
    return levels


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, np.float32).view(np.uint32)


@pytest.mark.parametrize("band", [1 << 20, 7, 64])
def test_banded_mip_levels_equal_the_whole_image_ones_bit_for_bit(monkeypatch, band):
    import worker.texture_atlas as atlas

    monkeypatch.setattr(atlas, "LEVEL_BAND_TEXELS", band)  # bands of one or a few rows
    rng = np.random.default_rng(3)
    for shape in [(1, 1), (1, 7), (7, 1), (5, 3), (33, 17), (64, 64), (3, 100)]:
        img = rng.random((*shape, 3)).astype(np.float32)
        got, want = atlas.mip_levels(img), whole_image_mip_levels(img)
        assert [g.shape for g in got] == [w.shape for w in want]
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(bits(g), bits(w), err_msg=f"{shape}, band {band}")


def test_banded_decode_into_the_atlas_equals_the_whole_image_decode(monkeypatch, tmp_path):
    import OpenImageIO as oiio

    import service.scene.texturefile as tf
    from service.scene.textures import ImageTexture
    from worker.assets import AssetSource
    from worker.texture_atlas import TextureAtlas

    monkeypatch.setattr(tf, "BAND_TEXELS", 37)  # a band of one or two rows of a 23-wide image
    rng = np.random.default_rng(5)
    for name, channels in (("rgb.png", 3), ("grey.png", 1)):
        px = rng.integers(0, 256, (19, 23, channels), dtype=np.uint8)
        out = oiio.ImageOutput.create(str(tmp_path / name))
        out.open(str(tmp_path / name), oiio.ImageSpec(23, 19, channels, oiio.UINT8))
        out.write_image(px)
        out.close()
        # whole image: decoded at once (the read_image of the old path), broadcast to RGB, sRGB undone
        inp = oiio.ImageInput.open(str(tmp_path / name))
        whole = np.asarray(inp.read_image(0, 0, 0, channels, oiio.FLOAT), np.float32).reshape(19, 23, channels)
        inp.close()
        whole = tf.srgb_to_linear(np.clip(np.repeat(whole, 3 // channels, axis=2), 0.0, 1.0))
        tex = ImageTexture(type="image", file=name)
        atlas = TextureAtlas()
        atlas.add(tex, AssetSource(base_dir=tmp_path), 10**6, "t")
        atlas.finish()
        np.testing.assert_array_equal(bits(atlas.texels[: 19 * 23, :3]), bits(whole.reshape(-1, 3)), err_msg=name)
        levels = whole_image_mip_levels(whole)
        np.testing.assert_array_equal(bits(atlas.texels[19 * 23 :, :3]), bits(np.concatenate([lv.reshape(-1, 3) for lv in levels[1:]])))


def test_occupancy_by_slabs_equals_the_whole_grid_one(monkeypatch):
    import worker.integrators.volume as vol

    rng = np.random.default_rng(2)
    grid = (rng.random((37, 9, 14)) * (rng.random((37, 1, 1)) > 0.5)).astype(np.float32)  # empty and full layers
    table = np.zeros((64, 4), np.float32)
    table[40:, 3] = 1.0  # opaque only above 0.63
    lo, hi = vol.block_density_range(grid)  # the whole grid at once
    scale = 63 / 1.0
    i0 = np.clip(np.floor((lo.astype(np.float64)) * scale) - 1, 0, 63).astype(np.int64)
    i1 = np.clip(np.floor((hi.astype(np.float64)) * scale) + 2, 0, 63).astype(np.int64)
    visible = np.concatenate([[0], np.cumsum(table[:, 3] > 0.0)])
    want = ((visible[i1 + 1] - visible[i0]) > 0).astype(np.uint8)
    assert 0 < want.sum() < want.size
    for slab in (1, 2, 3, 100):
        monkeypatch.setattr(vol, "OCCUPANCY_SLAB_BLOCKS", slab)
        np.testing.assert_array_equal(vol.occupancy(grid, 1.0, table, 0.0, 1.0), want)


TEXTURE_CHILD = """
import sys, json
from pathlib import Path
import numpy as np
from service.scene.textures import ImageTexture
from worker.assets import AssetSource
from worker.texture_atlas import TextureAtlas
def peak():
    return int([l for l in open("/proc/self/status") if l.startswith("VmHWM:")][0].split()[1]) * 1024
folder = Path(sys.argv[1])
atlas = TextureAtlas()
atlas.add(ImageTexture(type="image", file="t.png"), AssetSource(base_dir=folder), 1 << 40, "t")  # warm up: imports, OIIO
atlas.finish()
base = peak()
atlas = TextureAtlas()
atlas.add(ImageTexture(type="image", file=sys.argv[2]), AssetSource(base_dir=folder), 1 << 40, "t")
atlas.finish()
print(json.dumps({"increment": peak() - base, "device": atlas.texels.nbytes + atlas.levels.nbytes}))
"""


def test_a_texture_atlas_peaks_at_its_device_bytes(tmp_path):
    from bench.asset_memory import zero_png

    (tmp_path / "t.png").write_bytes(zero_png(16, 16))
    (tmp_path / "big.png").write_bytes(zero_png(2048, 2048))  # 85 MiB of RGBA levels
    out = subprocess.run(
        [sys.executable, "-c", TEXTURE_CHILD, str(tmp_path), "big.png"], capture_output=True, text=True, cwd=REPO, check=True
    )
    got = __import__("json").loads(out.stdout.split("\n")[-2])
    # whole-image decodes, float64 mip copies and the atlas's concatenation took ~3x (255 MiB); now the
    # atlas and one band's temporaries (the decode, its sRGB curve, a mip band in float64: < 6 bands of float RGB)
    from service.scene.texturefile import BAND_TEXELS

    assert got["increment"] < got["device"] + 6 * BAND_TEXELS * 12, got


VOLUME_CHILD = """
import sys, json
from pathlib import Path
import numpy as np
from service.scene.volume import Volume
from worker.integrators.volume import load_volume_grid, occupancy, transfer_table
from worker.assets import AssetSource
def peak():
    return int([l for l in open("/proc/self/status") if l.startswith("VmHWM:")][0].split()[1]) * 1024
vol = Volume.model_validate(json.loads(sys.argv[2]))
assets = AssetSource(base_dir=Path(sys.argv[1]))
base = peak()
grid = load_volume_grid(vol, assets, 1 << 30)
table, d0, d1 = transfer_table(vol)
occ = occupancy(grid, vol.density_scale, table, d0, d1)
print(json.dumps({"increment": peak() - base, "device": grid.nbytes + occ.nbytes, "occupied": int(occ.sum())}))
"""


def test_a_volume_grid_and_its_occupancy_peak_near_their_device_bytes(tmp_path):
    n = 256
    grid = np.lib.format.open_memmap(tmp_path / "g.npy", mode="w+", dtype=np.float32, shape=(n, n, n))  # 64 MiB
    grid[n // 4 : n // 2] = 0.8
    grid.flush()
    del grid
    vol = Volume(
        file="g.npy",
        bounds={"min": [-1, -1, -1], "max": [1, 1, 1]},
        transfer={"points": [[0.0, 0, 0, 0, 0], [1.0, 1, 1, 1, 1]]},
        step=0.05,
    )
    out = subprocess.run(
        [sys.executable, "-c", VOLUME_CHILD, str(tmp_path), vol.model_dump_json()], capture_output=True, text=True, cwd=REPO, check=True
    )
    got = __import__("json").loads(out.stdout.split("\n")[-2])
    assert got["occupied"] > 0
    # the float grid and a slab: the file's bytes beside the grid (2x), numpy's copy of them and the
    # whole-grid occupancy temporaries (2.5x the grid) are gone (the file is mapped, a slab's pages let go)
    from service.scene.volumefile import FINITE_CHECK_VOXELS

    assert got["increment"] < got["device"] + 2 * FINITE_CHECK_VOXELS * 4, got  # (measured: 88 MiB; before: 184)
