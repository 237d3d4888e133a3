"""The in-memory tile EXR writer (service/protocol/tile_exr.py) against OpenImageIO's:
what each writes reads back (through OpenImageIO, as the API reads uploads) to the same
tile, windows, attributes and bit-identical pixels of every channel."""

from __future__ import annotations

import numpy as np
import OpenImageIO as oiio
import pytest

from service.imagefiles import image_bytes
from service.protocol.tile_exr import read_exr_bytes
from service.protocol.tile_result import CHANNELS, TileResult
from service.scene.file_bytes import bytes_to_file
from service.scene.tiles import Tile


def random_result(rng: np.random.Generator, x0: int, y0: int, w: int, h: int, margin: int, sample_range) -> TileResult:
    tile = Tile(7, x0, y0, x0 + w, y0 + h)
    region = Tile(7, max(0, x0 - margin), max(0, y0 - margin), x0 + w + margin, y0 + h + margin)
    rh, rw = region.height, region.width
    result = TileResult(
        tile=tile,
        region=region,
        sum_wl=rng.normal(size=(rh, rw, 4)).astype(np.float32),  # negative values too (filter lobes)
        sum_w=rng.random((rh, rw), np.float32),
        aov_sum=rng.normal(size=(h, w, 7)).astype(np.float32),
        aov_count=rng.integers(0, 64, (h, w)).astype(np.float32),
        samples=int(rng.integers(1, 1 << 20)),
        seconds=float(rng.random()),
    )
    result.sample_range = sample_range
    return result


@pytest.mark.parametrize(
    "x0, y0, w, h, margin, sample_range",
    [(0, 0, 16, 16, 2, (0, 16)), (48, 16, 13, 7, 3, (16, 48)), (5, 90, 1, 1, 0, None), (64, 0, 64, 64, 1, (0, 1))],
)
def test_in_memory_exr_reads_back_like_openimageio_s(x0, y0, w, h, margin, sample_range):
    result = random_result(np.random.default_rng(x0 * 31 + y0), x0, y0, w, h, margin, sample_range)
    ours = result.to_exr_bytes(256, 128)
    theirs = image_bytes(lambda path: result.write_exr(path, 256, 128), ".exr")
    a, b = TileResult.from_exr_bytes(ours), TileResult.from_exr_bytes(theirs)
    for got in (a, b):
        assert (got.tile, got.region, got.samples, got.sample_range) == (result.tile, result.region, result.samples, sample_range)
        assert got.seconds == b.seconds == pytest.approx(result.seconds, rel=1e-6)  # both store a 32-bit float
        for name in ("sum_wl", "sum_w", "aov_sum", "aov_count"):
            assert np.array_equal(getattr(got, name), getattr(result, name)), name

    def spec_of(path: str):
        inp = oiio.ImageInput.open(path)
        try:
            s = inp.spec()
            return (s.x, s.y, s.width, s.height, s.full_x, s.full_y, s.full_width, s.full_height, sorted(s.channelnames))
        finally:
            inp.close()

    assert bytes_to_file(ours, spec_of, ".exr") == bytes_to_file(theirs, spec_of, ".exr")
    assert bytes_to_file(ours, spec_of, ".exr")[-1] == sorted(CHANNELS)


def test_a_non_finite_value_is_written_as_is_and_refused_on_reading():
    result = random_result(np.random.default_rng(3), 0, 0, 8, 8, 1, (0, 4))
    result.sum_w[2, 3] = np.nan
    with pytest.raises(ValueError, match="channel W: non-finite value at pixel"):
        TileResult.from_exr_bytes(result.to_exr_bytes(32, 32))


def test_an_attribute_name_over_31_bytes_reads_back():
    # (the file then carries the long-names flag; this OpenEXR also reads it without, so only the read back is checked)
    result = random_result(np.random.default_rng(5), 0, 0, 4, 4, 1, (0, 2))
    name = "clfarm:" + "x" * 40
    result.attributes = {name: "long"}

    def attribute(path: str):
        inp = oiio.ImageInput.open(path)
        try:
            return inp.spec().getattribute(name)
        finally:
            inp.close()

    assert bytes_to_file(result.to_exr_bytes(8, 8), attribute, ".exr") == "long"


def _fields(result: TileResult) -> tuple:
    arrays = tuple(getattr(result, n).tobytes() for n in ("sum_wl", "sum_w", "aov_sum", "aov_count"))
    return (result.tile, result.region, result.samples, result.seconds, result.sample_range, *arrays)


@pytest.mark.parametrize("x0, y0, w, h, margin", [(0, 0, 16, 16, 2), (48, 16, 13, 7, 3), (5, 90, 1, 1, 0)])
def test_the_in_memory_reader_reads_what_openimageio_reads(x0, y0, w, h, margin):
    result = random_result(np.random.default_rng(x0 + 7 * y0), x0, y0, w, h, margin, (0, 8))
    result.attributes = {"clfarm:worker": "w1"}
    ours = result.to_exr_bytes(256, 128)
    exr = read_exr_bytes(ours)
    assert exr is not None and exr.channels == tuple(sorted(CHANNELS)) and exr.attributes["clfarm:worker"] == "w1"
    fast, slow = TileResult.from_exr_bytes(ours), bytes_to_file(ours, TileResult._read_exr_oiio, ".exr")
    assert _fields(fast) == _fields(slow)
    # OpenImageIO's own file (another layout) is read by OpenImageIO, to the same result
    theirs = image_bytes(lambda path: result.write_exr(path, 256, 128), ".exr")
    assert _fields(TileResult.from_exr_bytes(theirs)) == _fields(slow)


def test_the_in_memory_reader_accepts_only_files_that_openimageio_reads_alike():
    """Damaged copies of a tile (every truncation, single-byte changes all over the header and
    tables): the reader declines (None, then OpenImageIO decides) or reads what OpenImageIO reads."""
    result = random_result(np.random.default_rng(11), 3, 2, 4, 3, 1, (0, 4))
    good = result.to_exr_bytes(16, 16)
    rng = np.random.default_rng(12)
    header_end = len(good) - 5 * (8 + 4 * 6 * 13) - 8 * 5  # the region is 6x5 pixels of 13 channels
    damaged = [good[:n] for n in range(0, len(good), 7)] + [good + b"\0"]
    for at in rng.integers(0, header_end + 60, 200):
        damaged.append(good[:at] + bytes([good[at] ^ int(rng.integers(1, 256))]) + good[at + 1 :])
    declined = 0
    for data in damaged:
        exr = read_exr_bytes(data)
        if exr is None:
            declined += 1
            continue
        inp = bytes_to_file(data, lambda p: _oiio_pixels(p), ".exr")
        assert inp is not None, "read here, refused by OpenImageIO"
        x, y, names, px = inp
        assert (exr.x, exr.y, sorted(exr.channels)) == (x, y, sorted(names))  # OpenImageIO puts R G B A first
        px = px.reshape(exr.pixels.shape)
        for i, name in enumerate(exr.channels):
            assert exr.pixels[..., i].tobytes() == px[..., names.index(name)].tobytes(), name
    assert declined > len(damaged) // 2  # most damage is caught here, not passed on


def _oiio_pixels(path: str):
    inp = oiio.ImageInput.open(path)
    if inp is None:
        return None
    try:
        s = inp.spec()
        px = inp.read_image(0, 0, 0, s.nchannels, oiio.FLOAT)
        return None if px is None else (s.x, s.y, list(s.channelnames), np.asarray(px, np.float32))
    finally:
        inp.close()
