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


def whole_image_envmap_distribution(image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """pdf, marginal and conditional CDFs of an (H, W, 3) image computed whole-image in float64 (pbrt-v4 12.5.2)."""
    lum = image.astype(np.float64) @ np.array([0.2126, 0.7152, 0.0722])
    lum = np.where(np.isfinite(lum) & (lum > 0), lum, 0.0)
    h, w = lum.shape
    f = lum * np.sin(np.pi * (np.arange(h) + 0.5) / h)[:, None]
    if not f.sum() > 0:
        f = np.ones_like(f)
    rows = f.sum(axis=1)
    cond = np.concatenate([np.zeros((h, 1)), np.cumsum(f, axis=1)], axis=1)
    cond = np.where(rows[:, None] > 0, cond / np.where(rows > 0, rows, 1)[:, None], np.arange(w + 1) / w)
    return f * (w * h / f.sum()), np.concatenate([[0], np.cumsum(rows)]) / rows.sum(), cond


@pytest.mark.parametrize("band", [1, 7, 64])
def test_a_banded_envmap_distribution_equals_the_whole_image_one(band):
    from worker.envmap_distribution import build

    rng = np.random.default_rng(11)
    for shape in [(1, 1), (5, 3), (33, 17), (16, 64)]:
        img = (rng.random((*shape, 3)) * 4).astype(np.float32)
        img[shape[0] // 2] = 0.0  # a black row: a uniform conditional CDF
        for image in (img, np.zeros_like(img)):  # (black: uniform (u, v))
            got, whole = build(image, band_texels=band), build(image, band_texels=1 << 30)
            for name in ("pdf", "marginal_cdf", "conditional_cdf"):
                np.testing.assert_array_equal(bits(getattr(got, name)), bits(getattr(whole, name)), err_msg=f"{shape} {name}")
            pdf, marginal, cond = whole_image_envmap_distribution(image)
            np.testing.assert_allclose(got.pdf, pdf, rtol=1e-6)
            np.testing.assert_allclose(got.marginal_cdf, marginal, rtol=1e-6, atol=1e-7)
            np.testing.assert_allclose(got.conditional_cdf, cond, rtol=1e-6, atol=1e-7)
            assert got.marginal_cdf[-1] == 1.0 and np.all(got.conditional_cdf[:, -1] == 1.0)


def test_an_envmap_decoded_into_its_buffer_equals_the_one_built_from_the_image(tmp_path):
    import OpenImageIO as oiio

    from service.scene import validate_scene
    from service.scene.texturefile import load_texture
    from worker.assets import AssetSource
    from worker.scene_compile import environment_image, envmap_buffer

    rng = np.random.default_rng(4)
    px = (rng.random((24, 48, 3)) * 3).astype(np.float32)
    out = oiio.ImageOutput.create(str(tmp_path / "sky.exr"))
    out.open(str(tmp_path / "sky.exr"), oiio.ImageSpec(48, 24, 3, oiio.FLOAT))
    out.write_image(px)
    out.close()
    scene = validate_scene(
        {
            "name": "sky",
            "camera": {"eye": [0, 0, 3], "target": [0, 0, 0], "fov": 40},
            "film": {"width": 16, "height": 16},
            "integrator": {"type": "path", "spp": 1},
            "materials": {"m": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5]}},
            "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 0.5, "material": "m"}],
            "lights": [{"type": "environment", "file": "sky.exr", "scale": 1.5, "rotation": [{"rotate_y": 30}]}],
        }
    )
    env = scene.environment()
    got = environment_image(scene, AssetSource(base_dir=tmp_path), 1 << 20)
    image = load_texture((tmp_path / "sky.exr").read_bytes(), "exr", "linear", clamp=False)
    want = envmap_buffer(image * np.float32(env.scale), env.rotation_matrix())
    np.testing.assert_array_equal(bits(got), bits(want))
    assert got.ctypes.data % 128 == 0  # (the device buffer is made over it, not over a copy)


ENVMAP_CHILD = """
import sys, json
from pathlib import Path
from service.scene import validate_scene
from worker.assets import AssetSource
from worker.scene_compile import environment_image
def peak():
    return int([l for l in open("/proc/self/status") if l.startswith("VmHWM:")][0].split()[1]) * 1024
folder = Path(sys.argv[1])
scene = validate_scene(json.loads(sys.argv[2]))
small = validate_scene({**json.loads(sys.argv[2]), "lights": [{"type": "environment", "file": "small.exr"}]})
environment_image(small, AssetSource(base_dir=folder), 1 << 40)  # warm up: imports, OIIO
base = peak()
buf = environment_image(scene, AssetSource(base_dir=folder), 1 << 40)
print(json.dumps({"increment": peak() - base, "device": buf.nbytes}))
"""


def test_an_envmap_peaks_near_its_device_bytes(tmp_path):
    from bench.asset_memory import envmap_scene

    envmap_scene(tmp_path, 8)
    (tmp_path / "sky.exr").rename(tmp_path / "small.exr")
    scene = envmap_scene(tmp_path, 1024)  # 2048 × 1024: a 40 MiB buffer
    out = subprocess.run(
        [sys.executable, "-c", ENVMAP_CHILD, str(tmp_path), __import__("json").dumps(scene)],
        capture_output=True,
        text=True,
        cwd=REPO,
        check=True,
    )
    got = __import__("json").loads(out.stdout.split("\n")[-2])
    # the buffer and one band's temporaries (the decode's band; float64 RGB, luminance, weights and CDF
    # of a distribution band: ~56 bytes a texel); the whole-image scaled copy, float64 work and
    # concatenation took 3.5x the buffer (at the limit: 4481 MiB for 1280)
    from service.scene.texturefile import BAND_TEXELS
    from worker.envmap_distribution import BAND_TEXELS as DIST_BAND

    assert got["increment"] < got["device"] + 2 * BAND_TEXELS * 12 + DIST_BAND * 64, got  # (measured: 90 MiB; before: 139)


def _nrrd_volume() -> Volume:
    """A volume of an NRRD grid ``g.nrrd`` over [-1, 1]³."""
    return Volume(
        format="nrrd",
        file="g.nrrd",
        bounds={"min": [-1, -1, -1], "max": [1, 1, 1]},
        transfer={"points": [[0, 0, 0, 0, 0], [1, 1, 1, 1, 1]]},
        step=0.05,
    )


def gzip_nrrd(grid: np.ndarray, codec: str = "gzip", skip: int = 0) -> bytes:
    import bz2
    import gzip

    nz, ny, nx = grid.shape
    head = f"NRRD0004\ntype: float\ndimension: 3\nsizes: {nx} {ny} {nz}\nendian: little\nencoding: {codec}\nbyte skip: {skip}\n\n"
    body = b"\x07" * skip + grid.astype("<f4").tobytes()
    return head.encode() + (gzip.compress(body, 1) if codec == "gzip" else bz2.compress(body))


@pytest.mark.parametrize("codec", ["gzip", "bzip2"])
def test_a_compressed_nrrd_grid_read_by_slabs_equals_the_grid(monkeypatch, codec):
    import service.scene.volumefile as vf

    rng = np.random.default_rng(8)
    grid = rng.random((13, 5, 7)).astype(np.float32)
    for slab_voxels, skip in ((1, 0), (70, 3), (1 << 22, 0)):  # slabs of one plane, two planes, the whole grid
        monkeypatch.setattr(vf, "FINITE_CHECK_VOXELS", slab_voxels)
        vol = _nrrd_volume()
        data = gzip_nrrd(grid, codec, skip)
        np.testing.assert_array_equal(vf.load_grid(data, vol), grid)
        assert vf.grid_problem(data, vol, 10**6) is None
        bad = grid.copy()
        bad[-1, -1, -1] = np.nan  # in the last slab
        assert "NaN" in str(vf.grid_problem(gzip_nrrd(bad, codec, skip), vol, 10**6))
        short = gzip_nrrd(grid[:-1], codec, skip).replace(b"sizes: 7 5 12", b"sizes: 7 5 13")
        with pytest.raises(vf.VolumeFileError, match=f"need {13 * 5 * 7 * 4}"):
            vf.load_grid(short, vol)


@pytest.mark.parametrize("codec", ["gzip", "bzip2"])
def test_a_backwards_byte_skip_is_refused_with_compressed_data_as_teem_refuses_it(codec):
    """Byte skip -1 (the grid is the data's last bytes) is the raw encoding's alone in teem (nrrdByteSkip:
    "can do backwards byte skip only in raw encoding"); with gzip it had to be inflated whole first."""
    import service.scene.volumefile as vf

    vol = _nrrd_volume()
    grid = np.ones((2, 3, 4), np.float32)
    data = gzip_nrrd(grid, codec, 0).replace(b"byte skip: 0", b"byte skip: -1")
    with pytest.raises(vf.VolumeFileError, match=f"byte skip -1 .* only valid with raw encoding, not {codec}"):
        vf.load_grid(data, vol)
    assert "only valid with raw encoding" in str(vf.grid_problem(data, vol, 10**6))
    raw = b"NRRD0004\ntype: float\ndimension: 3\nsizes: 4 3 2\nendian: little\nencoding: raw\nbyte skip: -1\n\n"
    np.testing.assert_array_equal(vf.load_grid(raw + b"junk" + grid.tobytes(), vol), grid)  # raw: the last bytes


def test_the_inflater_read_in_pieces_equals_the_whole_and_stops_at_its_bound():
    import bz2
    import gzip

    from service.scene.bounded_read import Inflater, TooLarge, inflate

    body = np.random.default_rng(1).integers(0, 4, 300_000, dtype=np.uint8).tobytes()
    for packed, codec in ((gzip.compress(body), "gzip"), (bz2.compress(body), "bzip2")):
        reader = Inflater(packed, codec, len(body))
        pieces = [reader.read(n) for n in (1, 70_000, 3, 1 << 20)]
        reader.finish()
        assert b"".join(pieces) == body == inflate(packed, codec, len(body))
        reader = Inflater(packed, codec, len(body) - 1)
        with pytest.raises(TooLarge):
            reader.read(10)
            reader.finish()


NRRD_CHILD = """
import sys, json
from pathlib import Path
from service.scene.volume import Volume
from worker.integrators.volume import load_volume_grid
from worker.assets import AssetSource
def peak():
    return int([l for l in open("/proc/self/status") if l.startswith("VmHWM:")][0].split()[1]) * 1024
vol = Volume.model_validate(json.loads(sys.argv[2]))
assets = AssetSource(base_dir=Path(sys.argv[1]))
base = peak()
grid = load_volume_grid(vol, assets, 1 << 30)
print(json.dumps({"increment": peak() - base, "device": grid.nbytes, "sum": float(grid.sum(dtype="f8"))}))
"""


def test_a_gzip_nrrd_grid_peaks_near_its_device_bytes(tmp_path):
    from bench.asset_memory import nrrd_volume_scene

    n = 256
    vol = Volume.model_validate(nrrd_volume_scene(tmp_path, n)["volume"])  # 64 MiB of float32, half of it 0.5
    out = subprocess.run(
        [sys.executable, "-c", NRRD_CHILD, str(tmp_path), vol.model_dump_json()], capture_output=True, text=True, cwd=REPO, check=True
    )
    got = __import__("json").loads(out.stdout.split("\n")[-2])
    assert got["sum"] == 0.5 * n**3 / 2
    # the grid and a slab or two: the whole inflated grid beside it (and its growing copies) is gone
    from service.scene.volumefile import FINITE_CHECK_VOXELS

    assert got["increment"] < got["device"] + 4 * FINITE_CHECK_VOXELS * 4, got  # (measured: 99 MiB; before: 142)
