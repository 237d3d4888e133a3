"""The EXR files: tile results and final frames read back with OpenImageIO,
channels, data types, windows and metadata intact."""

from __future__ import annotations

import json

import numpy as np
import pytest

from service import __version__
from service.imaging.assemble import FilmAccumulator
from service.imaging.exr import frame_metadata, read_exr, write_exr
from service.imaging.preview import write_png
from service.protocol.tile_result import TileResult
from service.scene import validate_scene
from service.scene.tiles import Tile, splat_region, tile_grid
from tests.scenes import cornell_path


def random_tile_result(rng, scene, tile):
    region = splat_region(tile, scene.film)
    return TileResult(
        tile=tile,
        region=region,
        sum_wl=rng.random((region.height, region.width, 4), dtype=np.float32),
        sum_w=rng.random((region.height, region.width), dtype=np.float32) + 0.1,
        aov_sum=rng.random((tile.height, tile.width, 7), dtype=np.float32),
        aov_count=np.full((tile.height, tile.width), 8, np.float32),
        samples=tile.pixels * 8,
        seconds=0.25,
    )


def test_tile_result_round_trip():
    rng = np.random.default_rng(1)
    scene = validate_scene(json.loads(cornell_path().read_text()))
    tile = tile_grid(scene.film)[9]
    r = random_tile_result(rng, scene, tile)
    back = TileResult.from_exr_bytes(r.to_exr_bytes(scene.film.width, scene.film.height))
    assert back.tile == r.tile and back.region == r.region
    for name in ("sum_wl", "sum_w", "aov_sum", "aov_count"):
        np.testing.assert_array_equal(getattr(back, name), getattr(r, name))
    assert back.samples == r.samples and back.seconds == pytest.approx(0.25)


def test_tile_result_rejects_garbage():
    with pytest.raises(ValueError):
        TileResult.from_exr_bytes(b"not an exr at all")


@pytest.mark.parametrize("half", [False, True])
def test_final_exr_round_trip(tmp_path, half):
    rng = np.random.default_rng(2)
    d = json.loads(cornell_path().read_text())
    d["film"].update(width=40, height=24, tile_size=16, half=half)
    d["film"]["crop"] = {"x0": 4, "y0": 2, "x1": 36, "y1": 22}
    scene = validate_scene(d)
    acc = FilmAccumulator(scene.film)
    for tile in tile_grid(scene.film):
        acc.add(random_tile_result(rng, scene, tile))
    img = acc.image()
    path = tmp_path / "frame.exr"
    write_exr(path, img, frame_metadata(scene, 1.5, __version__), half=half)
    channels, attrs = read_exr(path)
    assert set(channels) == {"R", "G", "B", "A", "Z", "N.X", "N.Y", "N.Z", "albedo.R", "albedo.G", "albedo.B"}
    x, y, w, h, fw, fh = attrs["__window__"]
    assert (x, y, w, h, fw, fh) == (4, 2, 32, 20, 40, 24)
    assert attrs["__formats__"]["R"] == ("half" if half else "float")
    assert attrs["__formats__"]["Z"] == "float"
    tol = 1e-3 if half else 0
    np.testing.assert_allclose(channels["R"], img.rgba[..., 0], rtol=tol)
    np.testing.assert_array_equal(channels["Z"], img.depth)
    assert attrs["clfarm:version"] == __version__
    assert attrs["clfarm:integrator"] == "path" and attrs["clfarm:spp"] == scene.integrator.spp
    assert json.loads(attrs["clfarm:filter"])["type"] == "gaussian"
    assert attrs["clfarm:render_seconds"] == pytest.approx(1.5)
    assert attrs["clfarm:scene_sha256"] == scene.sha256()
    w2c = np.array(attrs["worldToCamera"]).reshape(4, 4).T  # EXR matrices are row-vector form
    np.testing.assert_allclose(w2c, scene.camera.view_matrix(), atol=1e-6)
    png = tmp_path / "frame.png"
    write_png(png, img)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_assembly_adds_each_tile_once():
    rng = np.random.default_rng(3)
    scene = validate_scene(json.loads(cornell_path().read_text()))
    acc = FilmAccumulator(scene.film)
    tile = tile_grid(scene.film)[0]
    r = random_tile_result(rng, scene, tile)
    acc.add(r)
    before = acc.sum_wl.copy()
    acc.add(r)  # a duplicate delivery
    np.testing.assert_array_equal(acc.sum_wl, before)
    with pytest.raises(ValueError):
        acc.add(
            TileResult(
                tile=Tile(99, 300, 300, 310, 310),
                region=Tile(99, 300, 300, 310, 310),
                sum_wl=np.zeros((10, 10, 4), np.float32),
                sum_w=np.zeros((10, 10), np.float32),
                aov_sum=np.zeros((10, 10, 7), np.float32),
                aov_count=np.zeros((10, 10), np.float32),
            )
        )
