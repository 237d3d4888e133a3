"""Denoising with Intel Open Image Denoise (service/imaging/denoise.py, ``film.denoise``).

The claim that makes it worth having: the Cornell box at 16 spp, denoised, is
closer to Mitsuba's 4096-spp render (tests/data/cornell-mitsuba.exr, see
test_cornell_reference.py) than our own raw render at 64 spp. The 16-spp
render uses the box filter, as OIDN asks (a wider filter correlates the
noise of neighbouring pixels and the denoiser keeps it as detail; the
film.denoise description says so); the 64-spp render is the scene as it is
(the Gaussian filter Mitsuba used too). The RMSE leaves out the pixels
within 3 px of the emitter (radiance 18 next to 0.1), whose error is the
two filters' different reconstruction of that edge, not noise.

Measured here (RMSE away from the emitter): raw 16 spp box 0.019, denoised
0.003, raw 64 spp Gaussian 0.005.

Also: the raw channels are written as they would be without denoising, the
option round-trips through the contract, `clfarm denoise` adds the same
layer to an EXR afterwards, and a farm job with film.denoise has it.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from service import __version__
from service.imaging import denoise
from service.imaging.exr import AOV_CHANNELS, COLOR_CHANNELS, frame_metadata, read_exr, write_exr, write_frame
from service.scene import SceneError, validate_scene
from service.settings import Settings
from service.storage import Storage
from service.submission import Refused, Submission
from tests.farm_fixtures import REPO, assert_same_image, farm_factory, render_in_process, tiny_scene
from tests.scenes import cornell_path
from tests.test_cornell_reference import read_reference
from worker.render import render_frame

# pyoidn is in the test extra where it has wheels (x86-64 Linux and Windows); elsewhere only the refusal test runs.
needs_oidn = pytest.mark.skipif(not denoise.available(), reason="Open Image Denoise (pyoidn) is not installed here")

DENOISED = ("denoised.R", "denoised.G", "denoised.B")


def cornell(spp: int, **film) -> dict:
    d = json.loads(cornell_path().read_text())
    d["integrator"]["spp"] = spp
    d["film"].update(film)
    return d


def rgb(ch: dict, names=("R", "G", "B")) -> np.ndarray:
    return np.stack([ch[n] for n in names], axis=-1).astype(np.float64)


def away_from_the_light(ref: np.ndarray) -> np.ndarray:
    from scipy.ndimage import binary_dilation

    lum = ref @ np.array([0.2126, 0.7152, 0.0722])
    return ~binary_dilation(lum > 1.0, iterations=3)


def rmse(a: np.ndarray, b: np.ndarray, where: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b)[where] ** 2)))


@pytest.fixture(scope="module")
def renders(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("denoise")
    scene16 = validate_scene(cornell(16, filter={"type": "box"}, denoise=True))
    image16, s = render_frame(scene16)
    write_frame(tmp / "16-denoised.exr", image16, scene16, s, __version__)
    write_exr(tmp / "16-raw.exr", image16, frame_metadata(scene16, s, __version__))
    image64, _ = render_frame(validate_scene(cornell(64)))
    return {"dir": tmp, "image16": image16, "raw64": image64.rgba[..., :3].astype(np.float64), "ref": read_reference()}


@needs_oidn
def test_denoised_16_spp_is_closer_to_the_reference_than_raw_64_spp(renders):
    ch, attrs = read_exr(renders["dir"] / "16-denoised.exr")
    ref = renders["ref"]
    where = away_from_the_light(ref)
    assert where.mean() > 0.95, "the mask leaves out only the emitter's neighbourhood"
    denoised, raw16 = rmse(rgb(ch, DENOISED), ref, where), rmse(rgb(ch), ref, where)
    raw64 = rmse(renders["raw64"], ref, where)
    assert denoised < raw64, f"denoised 16 spp RMSE {denoised:.5f} vs raw 64 spp {raw64:.5f}"
    assert denoised < 0.5 * raw16, f"the denoiser removed too little: {raw16:.5f} -> {denoised:.5f}"
    assert "Open Image Denoise" in attrs["clfarm:denoiser"]
    # Over the whole frame the denoised image stays the same picture (the mean of every channel).
    np.testing.assert_allclose(rgb(ch, DENOISED).mean(axis=(0, 1)), ref.mean(axis=(0, 1)), rtol=0.02)


@needs_oidn
def test_the_raw_channels_are_kept_as_rendered(renders):
    with_layer, _ = read_exr(renders["dir"] / "16-denoised.exr")
    without, _ = read_exr(renders["dir"] / "16-raw.exr")
    assert set(with_layer) == set(without) | set(DENOISED)
    assert not set(DENOISED) & set(without)
    for name in COLOR_CHANNELS + AOV_CHANNELS:
        np.testing.assert_array_equal(with_layer[name], without[name], err_msg=name)
    assert not np.allclose(rgb(with_layer, DENOISED), rgb(with_layer), atol=1e-3), "the layer differs from the raw image"


@needs_oidn
def test_clfarm_denoise_adds_the_same_layer_to_an_exr(renders, tmp_path):
    out = tmp_path / "out.exr"
    run = subprocess.run(
        [sys.executable, "-m", "service.cli", "denoise", str(renders["dir"] / "16-raw.exr"), "-o", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    ch, attrs = read_exr(out)
    ref_ch, ref_attrs = read_exr(renders["dir"] / "16-raw.exr")
    for name in COLOR_CHANNELS + AOV_CHANNELS:
        np.testing.assert_array_equal(ch[name], ref_ch[name], err_msg=name)
    assert attrs["clfarm:spp"] == ref_attrs["clfarm:spp"] == 16 and attrs["__window__"] == ref_attrs["__window__"]
    at_assembly, _ = read_exr(renders["dir"] / "16-denoised.exr")
    np.testing.assert_allclose(rgb(ch, DENOISED), rgb(at_assembly, DENOISED), atol=1e-5)
    # Running it again on its own output replaces the layer rather than adding a second one.
    again = subprocess.run([sys.executable, "-m", "service.cli", "denoise", str(out), "-o", str(out)], cwd=REPO, capture_output=True)
    assert again.returncode == 0 and sorted(read_exr(out)[0]) == sorted(ch)


@needs_oidn
def test_clfarm_denoise_refuses_a_file_that_is_not_a_frame(tmp_path):
    bad = tmp_path / "scene.json"
    bad.write_text("{}")
    argv = [sys.executable, "-m", "service.cli", "denoise", str(bad), "-o", str(tmp_path / "o.exr")]
    run = subprocess.run(argv, cwd=REPO, capture_output=True, text=True)
    assert run.returncode == 2 and "scene.json" in run.stderr, run.stderr


@pytest.mark.parametrize("suffix", [".png", ".jpg"])
def test_clfarm_denoise_refuses_an_8_bit_picture_naming_it(tmp_path, suffix):
    """`clfarm denoise x.png` denoised the 8-bit sRGB values as if they were linear HDR radiance (exit 0,
    a layer of the wrong picture); now exit 2 naming the file and why, before the denoiser runs."""
    import OpenImageIO as oiio

    from tests.inprocess_cli import clfarm_in_process

    picture = tmp_path / f"photo{suffix}"
    spec = oiio.ImageSpec(8, 8, 3, oiio.UINT8)
    out = oiio.ImageOutput.create(str(picture))
    assert out.open(str(picture), spec) and out.write_image(np.full((8, 8, 3), 200, np.uint8))
    out.close()
    assert oiio.ImageInput.open(str(picture)) is not None, "OpenImageIO reads it: only the refusal stops it"
    r = clfarm_in_process("denoise", str(picture), "-o", str(tmp_path / "out.exr"))
    said = " ".join(r.output.split())
    assert r.exit_code == 2, said
    assert said.startswith(f"{picture}: not an OpenEXR file") and "sRGB" in said, said
    assert not (tmp_path / "out.exr").exists()


def test_a_farm_without_the_denoiser_refuses_film_denoise_naming_it(tmp_path, monkeypatch):
    monkeypatch.setattr(denoise, "available", lambda: False)
    submission = Submission(Settings(data=tmp_path), queue=None, storage=Storage(tmp_path))  # validation needs no queue
    with pytest.raises(Refused) as e:
        submission.validate(json.dumps(cornell(4, denoise=True)).encode())
    assert e.value.status == 422 and any(m.startswith("film.denoise: ") and "pip install pyoidn" in m for m in e.value.errors or [])
    submission.validate(json.dumps(cornell(4)).encode())  # without the option the scene is fine


def test_the_option_round_trips_through_the_contract():
    scene = validate_scene(cornell(4, denoise=True))
    assert scene.film.denoise is True
    again = validate_scene(scene.canonical_json())
    assert again.film.denoise is True and again.sha256() == scene.sha256()
    assert validate_scene(cornell(4)).film.denoise is False, "off unless asked for"
    assert validate_scene(cornell(4)).sha256() != scene.sha256(), "a denoised job is another render (and another cache key)"
    with pytest.raises(SceneError) as e:
        validate_scene(cornell(4, denoise="yes"))
    assert any(m.startswith("film.denoise") for m in e.value.messages), e.value.messages


def test_denoise_without_a_filter_given_reconstructs_with_the_box_it_wants():
    """film.denoise with the default Gaussian filter gave the denoiser noise spread over neighbouring
    pixels (kept as detail) without a word; the docs' "use box with it" was the only hint. Now a film
    that asks for the denoiser and names no filter gets the box; one that names a filter keeps it."""
    scene = tiny_scene(width=8, height=8, spp=1)
    del scene["film"]["filter"]
    assert validate_scene(scene).film.filter.type == "gaussian"  # the default, without denoise
    scene["film"]["denoise"] = True
    boxed = validate_scene(scene)
    assert boxed.film.filter.type == "box" and boxed.film.filter.radius == 0.5
    assert validate_scene(boxed.canonical_json()).sha256() == boxed.sha256()  # the stored scene is the same scene
    scene["film"]["filter"] = {"type": "gaussian"}
    assert validate_scene(scene).film.filter.type == "gaussian"  # asked for: kept


@needs_oidn
def test_a_farm_job_with_film_denoise_has_the_layer(farm_factory, tmp_path):
    farm = farm_factory(workers=1)
    scene = tiny_scene(width=32, height=32, tile=16, spp=8)
    scene["film"]["filter"] = {"type": "box"}
    scene["film"]["denoise"] = True
    res = farm.client.submit(scene)
    assert farm.wait_job(res["id"], timeout=180)["state"] == "done"
    farm.client.fetch_image(res["id"], tmp_path / "farm.exr")
    ch, attrs = read_exr(tmp_path / "farm.exr")
    assert set(DENOISED) <= set(ch) and "Open Image Denoise" in attrs["clfarm:denoiser"]
    assert_same_image(tmp_path / "farm.exr", render_in_process(scene))  # the raw channels, as rendered in process


@pytest.mark.parametrize("where", ["under-a-file", "a-folder", "not-exr"])
def test_clfarm_denoise_to_an_output_it_cannot_write_is_exit_2_naming_it(tmp_path, where):
    """`clfarm denoise IN -o /proc/x.exr` (or under a file) was an OSError traceback and exit 1 once
    the denoiser had run; now exit 2 naming -o, before anything is read."""
    from tests.inprocess_cli import clfarm_in_process

    source = tmp_path / "frame.exr"
    source.write_bytes(b"not read: -o is checked first")
    (tmp_path / "a-file").write_text("a file, not a folder")
    target = {"under-a-file": tmp_path / "a-file" / "out.exr", "a-folder": tmp_path, "not-exr": tmp_path / "out.png"}[where]
    r = clfarm_in_process("denoise", str(source), "-o", str(target))
    said = " ".join(r.output.split())
    assert r.exit_code == 2, said
    assert said.startswith(f"-o {target}"), said
    assert "Traceback" not in said and sorted(p.name for p in tmp_path.iterdir()) == ["a-file", "frame.exr"]


def write_test_exr(path, names, px, fmt="float", tiled=False, compression="zip") -> None:
    import OpenImageIO as oiio

    h, w = px.shape[:2]
    spec = oiio.ImageSpec(w, h, len(names), getattr(oiio, fmt.upper()))
    spec.channelnames = tuple(names)
    spec.attribute("compression", compression)
    if tiled:
        spec.tile_width = spec.tile_height = 16
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(px), out.geterror()
    out.close()


def hostile_exr(tmp_path, case: str):
    """A file `clfarm denoise` must refuse: each a header or a body that is not a flat single-part frame."""
    import struct

    import OpenImageIO as oiio

    path = tmp_path / f"{case}.exr"
    rgb = ("R", "G", "B")
    if case in ("huge-window", "over-max-pixels"):  # a 1x1 uncompressed file whose header claims far more
        write_test_exr(path, rgb, np.ones((1, 1, 3), np.float32), compression="none")
        data = bytearray(path.read_bytes())
        at = data.index(b"dataWindow\0box2i\0") + len(b"dataWindow\0box2i\0") + 4
        data[at : at + 16] = struct.pack("<4i", 0, 0, 7999 if case == "huge-window" else 8999, 7999)
        path.write_bytes(bytes(data))
        assert path.stat().st_size < 1000
    elif case == "truncated":
        write_test_exr(path, rgb, np.random.default_rng(1).random((64, 64, 3), np.float32))
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif case == "multi-part":
        specs = []
        for name in ("a", "b"):
            spec = oiio.ImageSpec(8, 8, 3, oiio.FLOAT)
            spec.channelnames = rgb
            spec.attribute("oiio:subimagename", name)
            specs.append(spec)
        out = oiio.ImageOutput.create(str(path))
        assert out.open(str(path), specs) and out.write_image(np.zeros((8, 8, 3), np.float32))
        assert out.open(str(path), specs[1], "AppendSubimage") and out.write_image(np.ones((8, 8, 3), np.float32))
        out.close()
    elif case == "deep":
        spec = oiio.ImageSpec(8, 8, 4, oiio.FLOAT)
        spec.channelnames = ("R", "G", "B", "Z")
        spec.deep = True
        deep = oiio.DeepData()
        deep.init(64, 4, (oiio.FLOAT,) * 4, spec.channelnames)
        out = oiio.ImageOutput.create(str(path))
        assert out.open(str(path), spec) and out.write_deep_image(deep)
        out.close()
    elif case == "1003-channels":
        write_test_exr(path, rgb + tuple(f"c{k}" for k in range(1000)), np.zeros((4, 4, 1003), np.float32))
    elif case == "no-B":
        write_test_exr(path, ("R", "G"), np.ones((8, 8, 2), np.float32))
    return path


HOSTILE = {
    "huge-window": "cannot decode the image (truncated or corrupt)",
    "over-max-pixels": "its data window is 9000x8000 pixels, more than the limit max_pixels=",
    "truncated": "cannot decode the image (truncated or corrupt)",
    "multi-part": "a multi-part EXR",
    "deep": "a deep EXR",
    "1003-channels": "1003 channels, more than the 64",
    "no-B": "has no channel B",
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_clfarm_denoise_refuses_a_hostile_exr_in_one_line(tmp_path, case):
    """Each was probed on the old reader: the huge window and the truncated file were "cannot reshape array
    of size 1", the multi-part file lost its second part without a word, the deep one an OSError traceback
    at the write, 1003 channels were taken. Now exit 2, one line naming the file and why, and a small peak
    (the header is checked before a pixel is decoded)."""
    import tracemalloc

    from tests.inprocess_cli import clfarm_in_process

    path = hostile_exr(tmp_path, case)
    tracemalloc.start()
    try:
        r = clfarm_in_process("denoise", str(path), "-o", str(tmp_path / "out.exr"))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    said = r.output.strip()
    assert r.exit_code == 2, said
    assert "Traceback" not in said and len(" ".join(said.split())) == len(said.replace("\n", " ")), said
    assert " ".join(said.split()).startswith(f"{path}: {HOSTILE[case]}"), said
    assert peak < 64 << 20, f"{peak / 2**20:.0f} MiB traced (an 8000x8000 RGB window is 732 MiB)"
    assert not (tmp_path / "out.exr").exists()


def clean_denoise(color, albedo=None, normal=None):
    return denoise.denoise_rgb(np.nan_to_num(color, nan=0.0, posinf=0.0), albedo, normal)


@needs_oidn
@pytest.mark.parametrize("case", ["half", "tiled", "nan-and-inf", "normals-without-albedo"])
def test_clfarm_denoise_of_an_odd_but_valid_exr_is_the_denoiser_on_its_values(tmp_path, case):
    """Half channels, a tiled file, NaN/Inf in the colour and the guides, N without albedo (OIDN refuses
    normals alone: it was a RuntimeError traceback): each denoised as the filter on the file's own values
    with non-finite ones 0 (the colour's by denoise_rgb, the guides' by OIDN itself), normals used only
    with an albedo."""
    from tests.inprocess_cli import clfarm_in_process

    rng = np.random.default_rng(7)
    color = rng.random((40, 40, 3), np.float32) * 2
    albedo = rng.random((40, 40, 3), np.float32)
    normal = np.zeros((40, 40, 3), np.float32)
    normal[..., 2] = 1
    names, px = ("R", "G", "B", "albedo.R", "albedo.G", "albedo.B", "N.X", "N.Y", "N.Z"), np.concatenate([color, albedo, normal], -1)
    fmt = "half" if case == "half" else "float"
    if case == "nan-and-inf":
        px[3, 3, 0], px[4, 4, 1], px[5, 5, 3], px[6, 6, 7] = np.nan, np.inf, np.nan, np.inf
    if case == "normals-without-albedo":
        names, px = names[:3] + names[6:], np.concatenate([color, normal], -1)
    source = tmp_path / "in.exr"
    write_test_exr(source, names, px, fmt=fmt, tiled=case == "tiled")
    r = clfarm_in_process("denoise", str(source), "-o", str(tmp_path / "out.exr"))
    assert r.exit_code == 0, r.output
    ch, attrs = read_exr(tmp_path / "out.exr")
    stored, _ = read_exr(source)
    c = rgb(stored).astype(np.float32)
    if case == "normals-without-albedo":
        expected = clean_denoise(c)
    else:
        a = np.nan_to_num(rgb(stored, ("albedo.R", "albedo.G", "albedo.B")), nan=0.0, posinf=1.0).astype(np.float32)
        n = np.nan_to_num(rgb(stored, ("N.X", "N.Y", "N.Z")), nan=0.0, posinf=1.0).astype(np.float32)
        expected = clean_denoise(c, np.clip(a, 0, 1), np.clip(n, -1, 1))
    got = rgb(ch, DENOISED)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, expected, atol=2e-3 if fmt == "half" else 1e-6, rtol=1e-3 if fmt == "half" else 0)
    assert attrs["__formats__"]["denoised.R"] == fmt
    for name in names:  # the raw channels as stored, non-finite values included
        np.testing.assert_array_equal(ch[name], stored[name], err_msg=name)


def test_clfarm_denoise_takes_max_pixels_from_the_settings(tmp_path):
    """The data window's limit is the settings' film limit (CLFARM_LIMIT_MAX_PIXELS), as for a render."""
    from tests.inprocess_cli import clfarm_in_process

    source = tmp_path / "frame.exr"
    write_test_exr(source, ("R", "G", "B"), np.ones((10, 12, 3), np.float32))
    r = clfarm_in_process("denoise", str(source), "-o", str(tmp_path / "out.exr"), env={"CLFARM_LIMIT_MAX_PIXELS": "119"})
    said = " ".join(r.output.split())
    assert r.exit_code == 2 and said.startswith(f"{source}: its data window is 12x10 pixels, more than the limit max_pixels=119"), said
