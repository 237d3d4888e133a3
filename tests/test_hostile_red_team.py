"""The red-team round's findings on files a scene or an import names, each a clear refusal naming the field or
the file (never a hang, an unnamed error, or a decode the limits do not bound), and the probes that already held.

Findings (fixed where the check belongs, the reader's module):

* an image is read only by OpenImageIO's reader of the format the scene declares (`service/scene/texturefile.py`):
  a TGA, BMP, HDR, PNM or DPX declared ``png`` reached those parsers in the API;
* a FIFO (or a folder) an import names is refused, not waited on (`service/importers/sources.py`);
* a glTF node scaled by 0 on an axis imports (`service/importers/gltf.py`): it was "a malformed value (LinAlgError)";
* a Mitsuba alpha bitmap past ``max_texture_texels`` is refused from its header, and one within it is turned into
  √α a band of rows at a time (`service/importers/mitsuba_maps.py`; a REST import of a 105 KB PNG took 3.4 GiB);
  an envmap's mean is summed by bands too (`service/importers/mitsuba.py`);
* an NRRD line or byte skip past the file's end, a header past 64 KiB, or sizes that are not plain integers are
  refused before pynrrd reads them (`service/scene/volumefile.py`; ``line skip: 999999999999`` spun a thread for ever);
* a ``file`` that is empty or holds a NUL is refused by the contract (`service/scene/types.py`), one the file system
  refuses (a component past 255 bytes) is exit 2 naming the field (`service/scene_files.py`), and so are textures
  past ``max_texture_texels`` in an in-process render (`service/cli.py`): they were tracebacks;
* a tile upload whose EXR's data window is not the tile's splat region is refused from the header, before
  OpenImageIO decodes it (`service/protocol/tile_result.py`; only the claimant, with its fence, gets that far), and
  so is a BDPT light image outside the film window (`service/imaging/light_image.py`);
* PLY face indices of a float type are refused, not cast (2.5 was read as vertex 2: `service/scene/meshfile.py`).

Real files, the real readers; the HTTP probes go to a real API (`api_farm`: real redis-server and uvicorn).
"""

from __future__ import annotations

import gzip
import json
import os
import struct
import threading
import tracemalloc
import zlib

import httpx
import numpy as np
import pytest
from farm_fixtures import api_farm, tiny_scene  # noqa: F401
from gltf_builder import quad_builder

from service.importers import FolderSource, ImportRefused, Options, import_bytes
from service.scene import Limits
from service.scene.meshfile import MeshFileError, load_mesh
from service.scene.texturefile import TextureFileError, load_texture, texture_problem
from service.scene.volume import Volume
from service.scene.volumefile import VolumeFileError, grid_problem, load_grid


@pytest.fixture(scope="module")
def http(api_farm):
    with httpx.Client(base_url=api_farm.url, timeout=60) as c:
        yield c


def oiio_bytes(suffix: str, width: int = 8, height: int = 8, value: float = 0.5, channels: int = 3, half: bool = False) -> bytes:
    """An image of one value written by OpenImageIO in the format of ``suffix``."""
    import tempfile

    import OpenImageIO as oiio

    fd, path = tempfile.mkstemp(suffix=suffix)
    os.close(fd)
    try:
        out = oiio.ImageOutput.create(path)
        out.open(path, oiio.ImageSpec(width, height, channels, oiio.HALF if half else oiio.UINT8 if suffix != ".hdr" else oiio.FLOAT))
        out.write_image(np.full((height, width, channels), value, np.float32))
        out.close()
        with open(path, "rb") as f:
            return f.read()
    finally:
        os.unlink(path)


def png_of_zeros(width: int, height: int) -> bytes:
    """An 8-bit RGB PNG of zeros, compressed row by row (a few hundred bytes per megatexel)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    z = zlib.compressobj(9)
    row = b"\0" * (width * 3 + 1)
    body = b"".join(z.compress(row) for _ in range(height)) + z.flush()
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", body) + chunk(b"IEND", b"")


def upload(http, data: bytes) -> str:
    r = http.post("/v1/assets", content=data)
    assert r.status_code in (200, 201), r.text
    return r.json()["sha256"]


# -- 1. an image is read by the reader of its declared format only ------------------------------------------


@pytest.mark.parametrize("suffix, declared", [(".tga", "png"), (".bmp", "png"), (".pnm", "png"), (".dpx", "jpg"), (".tga", "exr")])
def test_an_image_of_a_format_textures_may_not_be_is_refused_before_its_reader_parses_it(suffix, declared):
    data = oiio_bytes(suffix)
    texels, why = texture_problem(data, declared, 1 << 20)
    assert why is not None and f"is not {declared.upper()}" in why, why
    with pytest.raises(TextureFileError, match=f"is not {declared.upper()}"):
        load_texture(data, declared)


@pytest.mark.parametrize("suffix, declared", [(".exr", "png"), (".png", "exr"), (".hdr", "png"), (".hdr", "exr"), (".png", "jpg")])
def test_a_texture_format_named_wrongly_is_read_by_its_content(suffix, declared):
    # (exporters write a JPEG named .png): the pixels are the same as when the format is named rightly
    data = oiio_bytes(suffix, half=suffix == ".exr")
    real = {".hdr": "hdr", ".exr": "exr", ".png": "png"}[suffix]
    assert texture_problem(data, declared, 1 << 20) == (64, None)
    assert np.array_equal(load_texture(data, declared), load_texture(data, real))
    assert load_texture(data, real).shape == (8, 8, 3)


def test_an_image_of_another_format_is_a_422_naming_the_asset(http):
    tga = upload(http, oiio_bytes(".tga"))
    scene = tiny_scene()
    scene["materials"]["red"] = {"type": "diffuse", "reflectance": {"type": "image", "asset": tga, "format": "png"}}
    r = http.post("/v1/jobs", json=scene)
    assert r.status_code == 422, r.text
    assert any(e.startswith("materials.red.reflectance.asset:") and "is not PNG" in e for e in r.json()["errors"]), r.json()


# -- 2. a FIFO or a folder an import names is refused, not waited on ------------------------------------------


def _gltf_beside(folder) -> dict:
    d = quad_builder().doc([0], inline=False)
    d["nodes"] = [{"mesh": 0}]
    return d


@pytest.mark.parametrize("kind", ["fifo", "folder"])
def test_a_fifo_or_a_folder_an_import_names_is_refused_not_waited_on(tmp_path, kind):
    os.mkfifo(tmp_path / "scene.bin") if kind == "fifo" else (tmp_path / "scene.bin").mkdir()
    outcome: list[BaseException] = []

    def run():
        try:
            import_bytes("gltf", json.dumps(_gltf_beside(tmp_path)).encode(), "t.gltf", FolderSource(tmp_path), Limits(), Options())
        except BaseException as e:
            outcome.append(e)

    t = threading.Thread(target=run, daemon=True)  # a FIFO with no writer blocked open() for ever: never joined then
    t.start()
    t.join(60)
    assert not t.is_alive(), "the import waited on the FIFO"
    assert isinstance(outcome[0], ImportRefused) and "buffers[0].uri: 'scene.bin' is not a regular file" in outcome[0].messages[0]


# -- 3. a glTF node scaled by zero --------------------------------------------------------------------------


def _scaled_quad(scale) -> dict:
    d = quad_builder().doc([0])
    d["nodes"] = [{"mesh": 0, "scale": scale}]
    return d


def test_a_gltf_node_scaled_to_zero_imports_as_the_limit_of_small_scales(tmp_path):
    """A scale of 0 on an axis (valid glTF) flattens the mesh; its normals are those of ever smaller scales."""

    def mesh(scale):
        r = import_bytes("gltf", json.dumps(_scaled_quad(scale)).encode(), "t.gltf", FolderSource(tmp_path), Limits(), Options())
        return next(s for s in r.scene["shapes"] if s["type"] == "mesh")

    for flat, small in (([2, 3, 0], [2, 3, 1e-9]), ([0, 1, 1], [1e-9, 1, 1])):
        a, b = mesh(flat), mesh(small)
        np.testing.assert_allclose(a["vertices"], b["vertices"], atol=1e-8)
        np.testing.assert_allclose(a["normals"], b["normals"], atol=1e-6)
    assert np.allclose(mesh([2, 3, 0])["normals"], [0, 0, 1])  # the quad lies in z = 0: flattening z keeps its normal


def _popping_quad(case: str) -> dict:
    """A quad, animated over 1 s (frames 1-25 at 24 fps), whose scale is 0 at second 0.5 (frame 13); "resampled":
    under an animated parent (its keys world matrices at every frame). Or a static scale of [1, 0, 1] in a moving
    chain: "rest" on the quad, translated; "parent" on its static parent; "animated parent" on its translated parent."""
    b = quad_builder()
    times = b.accessor([[0.0], [0.5], [1.0]], "SCALAR")
    scales = b.accessor([[1, 1, 1], [0, 0, 0], [1, 1, 1]], "VEC3")
    moves = b.accessor([[0, 0, 0], [0.1, 0, 0], [0, 0, 0]], "VEC3")
    quad = b.node(mesh=0, **({"scale": [1, 0, 1]} if case == "rest" else {}))
    parented = case in ("resampled", "parent", "animated parent")
    roots = [b.node(children=[quad], **({"scale": [1, 0, 1]} if "parent" in case else {}))] if parented else [quad]
    d = b.doc(roots)
    d["cameras"] = [{"type": "perspective", "perspective": {"yfov": 1.2, "znear": 0.01}}]
    d["nodes"].append({"camera": 0, "translation": [0.5, 0.5, 3]})
    d["scenes"][0]["nodes"].append(len(d["nodes"]) - 1)
    channels = [{"sampler": 1, "target": {"node": 1, "path": "translation"}}] if case in ("resampled", "animated parent") else []
    if case in ("linear", "step", "resampled"):
        channels.append({"sampler": 0, "target": {"node": 0, "path": "scale"}})
    elif case != "animated parent":
        channels.append({"sampler": 1, "target": {"node": 0, "path": "translation"}})
    samplers = [{"input": times, "output": scales, "interpolation": "STEP" if case == "step" else "LINEAR"}]
    samplers.append({"input": times, "output": moves})
    d["animations"] = [{"channels": channels, "samplers": samplers}]
    return d


@pytest.mark.parametrize("case", ["linear", "step", "resampled", "rest", "parent", "animated parent"])
def test_an_animated_gltf_node_scaled_to_zero_imports_and_renders_as_a_speck(tmp_path, case):
    """A scale key of 0 (how exporters pop a node in or out) was refused ("a scale key is zero"), and passed on it
    would be a SceneError (clfarm's transforms must be invertible); a static scale of 0 in a moving chain was that
    SceneError, or under an animated parent "a malformed value (LinAlgError: Singular matrix)". Now the factor is
    FLAT_SCALE (warned), every frame renders finite, and where the scale is 0 the image is the empty scene's but for
    at most a pixel (the speck; a few for the 1e-3 sliver of a flattened axis); elsewhere the quad is seen."""
    from farm_fixtures import render_in_process

    from service.importers.gltf_animation import FLAT_SCALE
    from service.scene import validate_scene
    from service.scene.timeline import scene_at

    d = _popping_quad(case)
    r = import_bytes("gltf", json.dumps(d).encode(), "pop.gltf", FolderSource(tmp_path), Limits(), Options(spp=2, resolution=(12, 8)))
    assert any(f"imported as {FLAT_SCALE:g}" in w for w in r.warnings), r.warnings
    flat = case in ("rest", "parent", "animated parent")
    scene = validate_scene(r.scene)
    empty = render_in_process({**scene_at(scene, 1).model_dump(mode="json"), "shapes": [], "animation": None}).rgba
    for frame in (1, 7, 13, 19, 25):
        image = render_in_process(scene_at(scene, frame).model_dump(mode="json")).rgba
        assert np.all(np.isfinite(image)), frame
        differ = int(np.any(image != empty, axis=-1).sum())
        if flat or frame == 13 or (case == "step" and frame == 19):  # scale 0 (held by STEP to frame 25)
            assert differ <= (3 if flat else 1), (frame, differ)
        else:
            assert differ > 10, (frame, differ)


# -- 4. a Mitsuba alpha bitmap and an envmap: bounded decodes -------------------------------------------------

ROUGH = """<scene version="3.0.0">
<shape type="sphere"><bsdf type="roughconductor">
<texture type="bitmap" name="alpha"><string name="filename" value="r.png"/></texture>
</bsdf></shape></scene>"""


def _mitsuba(folder, text: str, limits: Limits):
    (folder / "s.xml").write_text(text)
    return import_bytes("mitsuba", text.encode(), "s.xml", FolderSource(folder), limits, Options(), key=str(folder / "s.xml"))


def test_a_mitsuba_alpha_bitmap_past_max_texture_texels_is_refused_from_its_header(tmp_path):
    (tmp_path / "r.png").write_bytes(png_of_zeros(2000, 1000))
    with pytest.raises(ImportRefused) as e:
        _mitsuba(tmp_path, ROUGH, Limits(max_texture_texels=1_999_999))
    text = e.value.messages[0]
    assert "(s.xml line 3)" in text and "'r.png'" in text and "2000x1000 = 2000000 texels" in text and "max_texture_texels=1999999" in text


def test_a_mitsuba_alpha_bitmap_within_the_limit_is_converted_in_bands(tmp_path):
    """A 4000×2000 PNG of zeros (a few KB): √α = √1e-4 = 0.01 at every texel (α clamped to 1e-4), with the
    import's peak allocation under the float32 result's size (decoded, converted and written a band of rows at a
    time; the whole decode and the float64 result were 2x that and more; before them, the whole-image float64 RGB
    copy and the sRGB curve's temporaries were over 1 GiB)."""
    (tmp_path / "r.png").write_bytes(png_of_zeros(4000, 2000))
    tracemalloc.start()
    try:
        result = _mitsuba(tmp_path, ROUGH, Limits())
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    result_bytes = 4000 * 2000 * 4  # the float32 √α, which is never whole either (written a band at a time)
    assert peak < result_bytes, f"peak {peak / 2**20:.0f} MiB for a {result_bytes / 2**20:.0f} MiB result"
    (name,) = [n for n in result.files if n.endswith("sqrt-alpha.exr")]
    derived = result.files[name].data
    assert derived is not None
    r = load_texture(derived, "exr", "linear", clamp=False)
    assert r.shape == (2000, 4000, 3) and np.allclose(r, 0.01)


def test_an_envmaps_mean_is_summed_in_bands(tmp_path):
    """A constant PNG envmap (not EXR or HDR: imported as its solid-angle mean) gives the constant, 64/255 (closed
    form), with the peak allocation under half the decoded float32 image: decoded and summed a band of rows at a time
    (the whole float32 decode was the image; before it a float64 copy and its weighted product were 4× that)."""
    (tmp_path / "e.png").write_bytes(oiio_bytes(".png", 4000, 2000, value=64 / 255))
    text = '<scene version="3.0.0">\n<emitter type="envmap"><string name="filename" value="e.png"/></emitter></scene>'
    tracemalloc.start()
    try:
        result = _mitsuba(tmp_path, text, Limits())
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    decoded = 4000 * 2000 * 3 * 4
    assert peak < decoded / 2, f"peak {peak / 2**20:.0f} MiB for a {decoded / 2**20:.0f} MiB image (never whole)"
    (env,) = [light for light in result.scene["lights"] if light["type"] == "environment"]
    np.testing.assert_allclose(env["radiance"], [64 / 255] * 3, rtol=1e-6)


def _whole_sqrt_alpha(path, raw: bool) -> np.ndarray:
    """The computation before the bands (the reference): the whole image in its stored type, its float64 α, √α."""
    import OpenImageIO as oiio

    from service.importers.mitsuba_maps import LUMINANCE, srgb_to_linear

    inp = oiio.ImageInput.open(str(path))
    spec = inp.spec()
    channels = 3 if spec.nchannels >= 3 else 1
    top = {oiio.UINT8: 255.0, oiio.UINT16: 65535.0}.get(spec.format.basetype)
    px = np.asarray(inp.read_image(0, 0, 0, channels, spec.format.basetype if top is not None else oiio.FLOAT))
    inp.close()
    colour = px.reshape(spec.height, spec.width, channels).astype(np.float64)
    if top is not None:
        colour /= top
        if not raw:
            colour = srgb_to_linear(colour)
    alpha = colour @ LUMINANCE if channels == 3 else colour[..., 0]
    return np.sqrt(np.clip(alpha, 1e-4, 1.0)).astype(np.float32)


def _write_image(path, px: np.ndarray, fmt: str, tiled: bool = False) -> None:
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(px.shape[1], px.shape[0], px.shape[2], getattr(oiio, fmt))
    if tiled:
        spec.tile_width = spec.tile_height = 16
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(px), out.geterror()
    out.close()


BANDED = {  # name: (suffix, OpenImageIO type, channels, tiled)
    "8-bit RGB PNG": (".png", "UINT8", 3, False),
    "16-bit grey PNG": (".png", "UINT16", 1, False),
    "8-bit RGBA PNG": (".png", "UINT8", 4, False),
    "float RGB EXR": (".exr", "FLOAT", 3, False),
    "tiled half RGB EXR": (".exr", "HALF", 3, True),
}


@pytest.mark.parametrize("case", sorted(BANDED))
@pytest.mark.parametrize("raw", [False, True])
def test_a_banded_sqrt_alpha_is_bit_identical_to_the_whole_computation(tmp_path, monkeypatch, case, raw):
    """√α converted a band of rows at a time (several bands here: BAND_TEXELS made small) is the whole-image
    computation's bit for bit, scanlines and tiles (bands of whole tile rows), 8/16-bit and float texels."""
    from service.importers import mitsuba_maps

    suffix, fmt, channels, tiled = BANDED[case]
    monkeypatch.setattr(mitsuba_maps, "BAND_TEXELS", 1000)
    rng = np.random.default_rng(3)
    px = rng.random((75, 61, channels), np.float32)
    px = (px * 255).astype(np.uint8) if fmt == "UINT8" else (px * 65535).astype(np.uint16) if fmt == "UINT16" else px
    path = tmp_path / f"alpha{suffix}"
    _write_image(path, px, fmt, tiled)
    derived = tmp_path / "sqrt-alpha.exr"
    derived.write_bytes(mitsuba_maps.sqrt_alpha_exr(path.read_bytes(), suffix, raw, 75 * 61))
    r = load_texture(derived, "exr", "linear", clamp=False)[..., 0]
    np.testing.assert_array_equal(r, _whole_sqrt_alpha(path, raw))


@pytest.mark.parametrize("tiled", [False, True])
def test_a_banded_envmap_mean_is_the_whole_computations_within_float64_rounding(tmp_path, monkeypatch, tiled):
    """The envmap's mean summed by bands (several: BAND_TEXELS made small) against the whole image's float64
    weighted sum (the computation before the bands; only the order of the additions differs)."""
    import OpenImageIO as oiio

    from service.importers import mitsuba_maps

    monkeypatch.setattr(mitsuba_maps, "BAND_TEXELS", 1000)
    px = np.random.default_rng(5).random((90, 180, 3), np.float32) * 4
    _write_image(tmp_path / "e.exr", px, "FLOAT", tiled)
    stored = np.asarray(oiio.ImageBuf(str(tmp_path / "e.exr")).get_pixels(oiio.FLOAT), np.float64)
    weight = np.sin((np.arange(90) + 0.5) / 90 * np.pi)
    whole = (stored * weight[:, None, None]).sum(axis=(0, 1)) / (weight.sum() * 180)
    text = '<scene version="3.0.0">\n<emitter type="envmap"><string name="filename" value="e.exr"/></emitter></scene>'
    from service.importers.mitsuba import _MitsubaImport

    ours = _MitsubaImport(FolderSource(tmp_path), Limits(), Options(), "s.xml")._envmap_mean("e.exr", "<emitter>")
    np.testing.assert_allclose(ours, whole, rtol=1e-12)
    assert _mitsuba(tmp_path, text, Limits()).scene  # and the import itself takes it (an EXR envmap: its file)


# -- 4b. NRRD headers: skips past the end, a long header, sizes that are not integers ------------------------

TRANSFER = {"points": [[0, 1, 1, 1, 0], [1, 1, 1, 1, 0.5]]}
NRRD_VOLUME = Volume.model_validate({"asset": "0" * 64, "format": "nrrd", "transfer": TRANSFER, "step": 0.1})


def _nrrd(fields: str = "", sizes: str = "2 2 2", data: bytes = bytes(8), encoding: str = "raw") -> bytes:
    head = f"NRRD0004\ntype: uint8\ndimension: 3\nsizes: {sizes}\nendian: little\nencoding: {encoding}\n{fields}\n"
    return head.encode() + data


def _grid_problem_within(data: bytes, seconds: float = 60.0) -> str | None:
    """`grid_problem` of ``data`` run in a thread: a regression that spins for ever fails the test, not the run."""
    answer: list = []
    t = threading.Thread(target=lambda: answer.append(grid_problem(data, NRRD_VOLUME, 512**3)), daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), "grid_problem did not return"
    return answer[0]


@pytest.mark.parametrize("encoding", ["raw", "gzip"])
def test_an_nrrd_skip_past_the_end_of_the_file_is_refused_at_once(encoding):
    """pynrrd reads one line per line skipped, past the end too: a 100-byte file's ``line skip: 999999999999``
    spun the API's thread for hours."""
    body = gzip.compress(bytes(8)) if encoding == "gzip" else bytes(8)
    for field, needle in (
        ("line skip: 999999999999", "line skip 999999999999 passes"),
        ("byte skip: 9999999999", "byte skip 9999999999 passes"),
    ):
        data = _nrrd(field + "\n", data=body, encoding=encoding)
        assert needle in (_grid_problem_within(data) or ""), field
        with pytest.raises(VolumeFileError, match=needle):
            load_grid(data, NRRD_VOLUME)
    assert _grid_problem_within(_nrrd("line skip: 1\n", data=b"a line to skip\n" + body, encoding=encoding)) is None  # an honest skip reads


def test_an_nrrd_header_past_64_kib_is_refused_before_pynrrd_parses_it():
    """400 000 key/value lines took pynrrd 8 s (some 50 000 lines a second), and an upload may be 512 MB."""
    data = _nrrd("".join(f"k{i}:=v\n" for i in range(20_000)))
    assert "the NRRD header is longer than 65536 bytes" in (_grid_problem_within(data) or "")


@pytest.mark.parametrize("sizes", ["2.5 2 2", "9223372036854775807 2 2", "-2 2 2", "2 2 0x2"])
def test_nrrd_sizes_that_are_not_plain_integers_are_named(sizes):
    """pynrrd casts each size to int64: 2.5 was read as 2, 2^63 - 1 and longer wrapped to -2^63 (whose message named
    a size the file does not hold)."""
    assert f"the NRRD sizes {sizes!r} are not all integers" in (_grid_problem_within(_nrrd(sizes=sizes)) or "")


def test_nrrd_skips_and_sizes_are_a_422_at_submit(http):
    sha = upload(http, _nrrd("line skip: 999999999999\n"))
    scene = tiny_scene()
    scene["integrator"] = {"type": "volume", "spp": 1}
    scene["volume"] = {"asset": sha, "format": "nrrd", "step": 0.05, "transfer": TRANSFER}
    r = http.post("/v1/jobs", json=scene)
    assert r.status_code == 422, r.text
    assert any(e.startswith("volume.asset:") and "line skip 999999999999 passes" in e for e in r.json()["errors"]), r.json()


# -- 4c. file names a scene gives the CLI: NUL, empty, a component past 255 bytes ---------------------------


@pytest.mark.parametrize(
    "name, needle",
    [
        ("ok\x00.obj", "shapes[3].file: must be a non-empty path without NUL characters"),
        ("", "shapes[3].file: must be a non-empty path without NUL characters"),
        ("a" * 300 + ".obj", "shapes[3].file: cannot read " + "a" * 40),
    ],
    ids=["nul", "empty", "name-too-long"],
)
@pytest.mark.parametrize("command", ["render", "submit"])
def test_a_file_name_no_path_can_hold_is_exit_2_naming_the_field(tmp_path, name, needle, command):
    """A NUL was a ValueError traceback, an empty name an AssetError mid-render, a 300-byte name an OSError."""
    from inprocess_cli import clfarm_in_process

    scene = tiny_scene(width=8, height=8, tile=8, spp=1)
    scene["shapes"].append({"type": "mesh", "file": name, "format": "obj"})
    (tmp_path / "s.json").write_text(json.dumps(scene))
    args = ["-o", tmp_path / "o.exr", "--in-process"] if command == "render" else []
    r = clfarm_in_process(command, tmp_path / "s.json", *args, env={"CLFARM_URL": "http://127.0.0.1:9"})
    assert r.exit_code == 2 and "".join(needle.split()) in "".join(r.output.split()), r.output  # (rich wraps the long name)


def test_textures_past_max_texture_texels_are_exit_2_from_an_in_process_render(tmp_path):
    """The in-process render counts the images' texels in its texture atlas (TextureLimitError, from the headers):
    that was a traceback. A 8193x8192 PNG of zeros (a few hundred KB) is one row past the default limit, 8192²."""
    from inprocess_cli import clfarm_in_process

    (tmp_path / "t.png").write_bytes(png_of_zeros(8193, 8192))
    scene = tiny_scene(width=8, height=8, tile=8, spp=1)
    scene["materials"]["red"] = {"type": "diffuse", "reflectance": {"type": "image", "file": "t.png"}}
    (tmp_path / "s.json").write_text(json.dumps(scene))
    r = clfarm_in_process("render", tmp_path / "s.json", "-o", tmp_path / "o.exr", "--in-process")
    text = " ".join(r.output.split())
    assert (
        r.exit_code == 2 and "materials.red.reflectance: the textures' 67117056 texels exceed the limit max_texture_texels=67108864" in text
    ), r.output


# -- 4d. a tile upload whose EXR lies about its window ----------------------------------------------------


def _lying_tile_exr(path, width: int, height: int) -> None:
    """A zip-compressed tile EXR of zeros with every channel and the attributes of tile 0, whose data window is
    ``width`` x ``height`` (tile 0's splat region is 16 x 16): small on disk, large decoded."""
    import OpenImageIO as oiio

    from service.protocol.tile_result import CHANNELS

    spec = oiio.ImageSpec(width, height, len(CHANNELS), oiio.FLOAT)
    spec.channelnames = CHANNELS
    spec.attribute("compression", "zip")
    spec.attribute("clfarm:tile", 0)
    spec.attribute("clfarm:tile_window", "0 0 16 16")
    spec.attribute("clfarm:samples", 256)
    spec.attribute("clfarm:seconds", 0.25)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec), out.geterror()
    row = np.zeros((16, width, len(CHANNELS)), np.float32)
    for y in range(0, height, 16):
        out.write_scanlines(y, min(y + 16, height), 0, row[: min(16, height - y)])
    out.close()


def test_a_tile_exr_whose_data_window_is_not_the_tiles_is_refused_from_its_header(tmp_path):
    """4096 x 4096 x 13 float channels of zeros: 800 MB decoded (what OpenImageIO's read_image allocated before the
    window was compared), a few hundred KB on disk; with the expected region it is refused from the header."""
    from service.protocol.tile_result import TileResult
    from service.scene.tiles import Tile

    path = tmp_path / "liar.exr"
    _lying_tile_exr(path, 4096, 4096)
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=r"data window \[0, 4096\) x \[0, 4096\) is not the tile's splat region \[0, 16\)"):
            TileResult.read_exr(path, region=Tile(0, 0, 0, 16, 16))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 << 20, peak


def test_a_tile_upload_whose_exr_lies_about_its_window_is_a_422_naming_it(api_farm, tmp_path):
    from service.protocol.queue import Queue, connect

    queue = Queue(connect(api_farm.redis_url), lease_seconds=api_farm.settings.lease_seconds)
    try:
        jid = api_farm.client.submit(tiny_scene(width=16, height=16, tile=16, name="liar"))["id"]
        task, _ = queue.claim("w-liar")
        assert task.job == jid
        _lying_tile_exr(tmp_path / "liar.exr", 512, 512)
        body = (tmp_path / "liar.exr").read_bytes()
        r = api_farm.client.http.put(
            f"/v1/jobs/{jid}/tiles/0.exr",
            params={"fence": task.fence, "worker": "w-liar"},
            content=body,
            headers={"content-type": "image/x-exr"},
        )
        assert r.status_code == 422, r.text
        assert "body: not a tile result EXR: the EXR's data window [0, 512) x [0, 512) is not the tile's splat region" in r.json()["detail"]
    finally:
        queue.r.close()


def test_a_light_image_outside_the_film_window_is_refused_from_its_header(tmp_path):
    """A BDPT tile's second part (the light image) claiming 4096 x 4096 of zeros: refused from its header (it was
    decoded whole, then compared with the film window)."""
    import OpenImageIO as oiio

    from service.imaging.light_image import CHANNELS as LIGHT
    from service.protocol.tile_result import CHANNELS, TileResult
    from service.scene.tiles import Tile

    tile, light = oiio.ImageSpec(16, 16, len(CHANNELS), oiio.FLOAT), oiio.ImageSpec(4096, 4096, len(LIGHT), oiio.FLOAT)
    tile.channelnames, light.channelnames = CHANNELS, LIGHT
    for spec, name in ((tile, "tile"), (light, "light")):
        spec.full_width = spec.full_height = 16
        spec.attribute("compression", "zip")
        spec.attribute("name", name)
    for key, value in (("clfarm:tile", 0), ("clfarm:tile_window", "0 0 16 16"), ("clfarm:samples", 256), ("clfarm:seconds", 0.25)):
        tile.attribute(key, value)
    light.attribute("clfarm:light_image", 1)
    path = str(tmp_path / "light.exr")
    out = oiio.ImageOutput.create(path)
    assert out.open(path, [tile, light]), out.geterror()
    out.write_image(np.zeros((16, 16, len(CHANNELS)), np.float32))
    assert out.open(path, light, "AppendSubimage"), out.geterror()
    row = np.zeros((16, 4096, len(LIGHT)), np.float32)
    for y in range(0, 4096, 16):
        out.write_scanlines(y, y + 16, 0, row)
    out.close()
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=r"light image: window 0,0 4096x4096 lies outside the film window \(0, 0, 16, 16\)"):
            TileResult.read_exr(path, region=Tile(0, 0, 0, 16, 16), film_window=(0, 0, 16, 16))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 << 20, peak


# -- 5. probes that held (one line each in docs/security.md "Hostile input") -----------------------------------


def _ply(fmt: str, elements: list[tuple[str, int, list[str]]]) -> bytes:
    head = f"ply\nformat {fmt} 1.0\n"
    for name, count, props in elements:
        head += f"element {name} {count}\n" + "".join(f"property {p}\n" for p in props)
    return (head + "end_header\n").encode()


XYZ = ["float x", "float y", "float z"]
FACE = ["list uchar int vertex_indices"]
TRI = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "<f4").tobytes()
ONE_FACE = bytes([3]) + np.array([0, 1, 2], "<i4").tobytes()

HELD_MESHES = [
    ("ply", _ply("binary_little_endian", [("vertex", 2**31, XYZ), ("face", 1, FACE)]) + TRI, "declares 2147483648 vertex records"),
    ("ply", _ply("binary_little_endian", [("vertex", 10**30, XYZ), ("face", 1, FACE)]) + TRI, "the file ends first"),
    ("ply", _ply("binary_little_endian", [("vertex", -1, XYZ), ("face", 1, FACE)]) + TRI, "negative element count"),
    (
        "ply",
        _ply("binary_little_endian", [("vertex", 3, XYZ), ("face", 2**62, FACE)]) + TRI + ONE_FACE,
        "declares 4611686018427387904 faces",
    ),
    (
        "ply",
        _ply("binary_little_endian", [("vertex", 3, XYZ), ("face", 1, FACE)]) + TRI + bytes([255]) + ONE_FACE[1:],
        "the file ends first",
    ),
    ("ply", _ply("binary_little_endian", [("vertex", 3, XYZ), ("face", 1, FACE)]) + TRI[:20], "declares 3 vertex records"),
    (
        "ply",
        _ply("binary_little_endian", [("vertex", 3, XYZ), ("face", 1, ["list uint uint vertex_indices"])])
        + TRI
        + np.array([2**32 - 1, 0, 1, 2], "<u4").tobytes(),
        "bad properties of element 'face'",
    ),
    (
        "ply",
        _ply("binary_little_endian", [("vertex", 3, XYZ), ("face", 1, ["list int int vertex_indices"])])
        + TRI
        + np.array([-5, 0, 1, 2], "<i4").tobytes(),
        "fewer than 3 vertices",
    ),
    (
        "ply",
        _ply("binary_little_endian", [("vertex", 3, XYZ), ("face", 1, ["list uchar uint vertex_indices"])])
        + TRI
        + bytes([3])
        + np.array([0, 1, 2**31], "<u4").tobytes(),
        "face indices out of range",
    ),
    (
        "ply",
        _ply("binary_little_endian", [("vertex", 3, XYZ), ("face", 1, FACE), ("edge", 2**31, ["list uchar int x"])])
        + TRI
        + ONE_FACE
        + bytes(10),
        "declares 2147483648 edge records, the file ends at record 10",
    ),
    (
        "ply",
        _ply("ascii", [("vertex", 3, XYZ), ("face", 1, FACE)]) + b"0 0 0\n1 0 0\n0 1 0\n255 0 1\n",
        "face 0 claims 255 corners but its line gives 2",
    ),
    (
        "ply",
        _ply("ascii", [("vertex", 3, XYZ), ("face", 1, FACE)]) + b"0 0 0\n1 0 0\n0 1 0\n3 0 1 -2147483649\n",
        "face indices out of range",
    ),
    ("ply", _ply("ascii", [("vertex", 3, XYZ), ("face", 1, FACE)]) + b"0 0 " + b"9" * 10**6 + b"\n1 0 0\n0 1 0\n3 0 1 2\n", "non-finite"),
    ("obj", b"v " + b"1" * 10**7 + b" 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "line 1 ("),
    ("obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -2147483649\n", "line 4 ('f 1 2 -2147483649'): a corner's vertex index is out of range"),
    ("obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 18446744073709551617\n", "line 4"),
    ("obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/-2147483649 2/1 3/1\n", "texture coordinate index is out of range"),
    ("obj", b"v 1e39 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "max_coordinate=1000000"),
]


@pytest.mark.parametrize("fmt, data, needle", HELD_MESHES, ids=[f"{i}-{m[0]}" for i, m in enumerate(HELD_MESHES)])
def test_hostile_meshes_that_held_are_refused_naming_what(fmt, data, needle):
    with pytest.raises(MeshFileError) as e:
        load_mesh(data, fmt, max_coordinate=1e6, max_triangles=10**6)
    assert needle in str(e.value), str(e.value)


def test_an_obj_face_of_a_hundred_thousand_corners_is_a_fan_within_max_triangles():
    mesh = load_mesh(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf " + b"1 2 3 " * 33334 + b"\n", "obj", max_triangles=10**6)
    assert len(mesh.faces) == 100_000 and mesh.faces.max() == 2
    with pytest.raises(MeshFileError, match="max_triangles"):
        load_mesh(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf " + b"1 2 3 " * 33334 + b"\n", "obj", max_triangles=99_999)


def test_big_endian_and_uint_list_plys_read_as_the_little_endian_one():
    little = load_mesh(_ply("binary_little_endian", [("vertex", 3, XYZ), ("face", 1, FACE)]) + TRI + ONE_FACE, "ply")
    big = _ply("binary_big_endian", [("vertex", 3, XYZ), ("face", 1, FACE)])
    big += np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], ">f4").tobytes() + bytes([3]) + np.array([0, 1, 2], ">i4").tobytes()
    uint = _ply("binary_little_endian", [("vertex", 3, XYZ), ("face", 1, ["list uint uint vertex_indices"])]) + TRI
    uint += np.array([3, 0, 1, 2], "<u4").tobytes()
    for other in (load_mesh(big, "ply"), load_mesh(uint, "ply")):
        np.testing.assert_array_equal(other.vertices, little.vertices)
        np.testing.assert_array_equal(other.faces, little.faces)


def _png_header_only(width: int, height: int, depth: int = 8, colour: int = 2, palette: bytes | None = None) -> bytes:
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    out = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0))
    if palette is not None:
        out += chunk(b"PLTE", palette)
    return out + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b"")


def _exr_with_window(xmin: int, ymin: int, xmax: int, ymax: int) -> bytes:
    data = bytearray(oiio_bytes(".exr", 4, 4, half=True))
    at = data.find(b"dataWindow\0box2i\0") + len(b"dataWindow\0box2i\0") + 4
    data[at : at + 16] = struct.pack("<iiii", xmin, ymin, xmax, ymax)
    return bytes(data)


HELD_IMAGES = [
    ("png", _png_header_only(65535, 65535), "probably a corrupt or malicious header"),
    ("png", _png_header_only(2**31 - 1, 1), "Invalid IHDR data"),
    ("png", _png_header_only(4, 4, 16, 3, palette=b"\0" * 6), "Invalid IHDR data"),
    ("png", _png_header_only(4, 4, 8, 3), "Missing PLTE"),
    ("png", _png_header_only(64, 64), "truncated or corrupt"),
    ("exr", _exr_with_window(0, 0, 2**30, 2**30), "Invalid data window"),
    ("exr", _exr_with_window(-(2**31), -(2**31), 2**31 - 1, 2**31 - 1), "Invalid data window"),
    ("exr", _exr_with_window(10, 10, 0, 0), "Invalid data window"),
]


@pytest.mark.parametrize("fmt, data, needle", HELD_IMAGES, ids=[f"{i}-{m[0]}" for i, m in enumerate(HELD_IMAGES)])
def test_hostile_image_headers_that_held_are_refused_undecoded(fmt, data, needle):
    tracemalloc.start()
    try:
        texels, why = texture_problem(data, fmt, 64 << 20)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert texels == 0 and why is not None and needle in why, why
    assert peak < 16 << 20


# -- 6. PLY face indices of a float type (found with part 5's helpers) ----------------------------------------


def test_ply_face_indices_of_a_float_type_are_refused_not_cast():
    """``property list uchar float vertex_indices`` with an index 2.5 was read as the face (0, 1, 2): cast, silently."""
    head = _ply("binary_little_endian", [("vertex", 3, XYZ), ("face", 1, ["list uchar float vertex_indices"])])
    binary = head + TRI + bytes([3]) + np.array([0, 1, 2.5], "<f4").tobytes()
    ascii_ = _ply("ascii", [("vertex", 3, XYZ), ("face", 1, ["list uchar double vertex_indices"])]) + b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2.5\n"
    for data, kind in ((binary, "float"), (ascii_, "double")):
        with pytest.raises(MeshFileError, match=f"vertex_indices are of type {kind}; indices must be integers"):
            load_mesh(data, "ply")
