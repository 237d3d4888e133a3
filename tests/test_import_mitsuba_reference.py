"""Mitsuba XML scenes rendered by clfarm after import agree with Mitsuba 3's own renders of the same XML.

tests/data/import/mitsuba/NAME.exr is Mitsuba 3.9.1's render (scalar_rgb, 1024 spp or more) of
NAME.xml beside it, made by ``python -m bench.mitsuba_import_references``. Together the scenes
hold every plugin docs/import.md calls supported: sensors perspective (cornell_box, metals,
glass, textured, wrap, normalmap), thinlens (rough), orthographic (ortho_envmap); rfilters box,
tent, gaussian, mitchell (rough), catmullrom (ortho_envmap); shapes rectangle, cube, sphere,
obj, ply, disk (disks: a checkerboard at its polar (u, v), an elliptic one-sided emitter turned
by flip_normals; and a ply quad's float vertex colours as a mesh_attribute reflectance; checkers: one
checkerboard on an obj, a ply, a rectangle, a disk, and on shapes whose v a bitmap turns); BSDFs
diffuse one- and two-sided, conductor (presets, eta/k, the default mirror),
roughconductor, roughdielectric, thindielectric (rough), dielectric (glass), roughplastic
(rough_plastic: linear and nonlinear, three roughnesses, a tinted coat, GGX; rough_plastic_beckmann:
the same with Mitsuba's default Beckmann; and approximated),
plastic (plastic: Mitsuba's default and nonlinear, a tinted coat, a bitmap and a twosided
checkerboard diffuse_reflectance; its reference at 4096 spp),
roughdielectric under point, spot and directional emitters (rough_glass),
roughconductor and roughdielectric with the Beckmann distribution (beckmann),
normalmap (normalmap: approximated, its warning expected); the once approximated plastic,
roughplastic and emitting disk beside a roughdielectric (approximated: bounds of their own,
under an area light and an environment, see below); textures bitmap (textured; wrap:
repeat / mirror / clamp under a to_uv scale and translation, nearest and bilinear) and
checkerboard; emitters area, point, constant, spot and directional (rough), envmap
(ortho_envmap); and Mitsuba's own ``cornell_box``. The references are stored, so nothing here
needs Mitsuba. Ours must agree in every channel's mean (0.5 %) and block by block, as
tests/test_cornell_reference.py asks (the approximated scene: within what its approximations
measured, APPROXIMATED_BOUNDS); each scene renders at the fewest samples that keep its
noise well inside those bounds (SCENES), so that the file stays fast.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from service.importers import Options, import_path, write_imported
from service.scene import validate_scene
from tests.image_blocks import assert_blocks_agree, assert_means_agree, blocks
from worker.assets import AssetSource
from worker.render import render_frame

FOLDER = Path(__file__).parent / "data" / "import" / "mitsuba"
# scene: (clfarm's samples per pixel, the warnings its approximated plugins give: a fragment each)
SCENES = {
    "cornell_box": (256, []),
    "metals": (256, []),
    "glass": (512, []),
    "textured": (128, []),
    "rough": (1024, []),
    "rough_glass": (1536, []),  # (three delta lights: since the lights are picked half evenly, 512 spp read 0.54 % red)
    "beckmann": (512, []),
    "ortho_envmap": (128, []),
    "wrap": (64, []),
    "normalmap": (128, ["the tangent frame"]),
    "plastic": (384, []),
    "rough_plastic": (256, []),
    "rough_plastic_beckmann": (256, []),
    "disks": (512, []),
    "checkers": (64, ["the tangent frame"]),
    "approximated": (256, []),
}
# The approximated scene's bounds (its name is from when its plugins were approximations): what it measured against
# Mitsuba (docs/import.md: means 1.0006 / 1.0027 / 1.0026 at 256 spp, blocks 0.0042 / 0.0142, with the plastic then a
# GGX coat of alpha 1e-4 and the disk a fan), with the noise of 256 spp on top.
APPROXIMATED_BOUNDS = {"means_rtol": 0.01, "blocks_mean": 0.01, "blocks_max": 0.04}
EXACT_BOUNDS = {"means_rtol": 5e-3, "blocks_mean": 0.005, "blocks_max": 0.04}


def _bounds(name: str) -> dict:
    return APPROXIMATED_BOUNDS if name == "approximated" else EXACT_BOUNDS


def _reference(name: str) -> np.ndarray:
    import OpenImageIO as oiio

    buf = oiio.ImageBuf(str(FOLDER / f"{name}.exr"))
    return np.asarray(buf.get_pixels(oiio.FLOAT), np.float64)[..., :3]


def _ours(name: str, folder: Path):
    """clfarm's render of the imported NAME.xml (the scene and its files, derived ones too, written in ``folder``)."""
    spp, _ = SCENES[name]
    result, source = import_path(FOLDER / f"{name}.xml", options=Options(spp=spp))
    write_imported(result, source, folder / "scene.json")
    image, _ = render_frame(validate_scene(result.scene), AssetSource(base_dir=folder))
    return image.rgba[..., :3].astype(np.float64), result.warnings


@pytest.fixture(scope="module", params=list(SCENES))
def ours_and_reference(request, tmp_path_factory):
    ours, warnings = _ours(request.param, tmp_path_factory.mktemp(request.param))
    return request.param, ours, _reference(request.param), warnings


def test_exact_plugins_import_without_warnings(ours_and_reference):
    """Only the approximated plugins warn, each once."""
    name, _, _, warnings = ours_and_reference
    expected = SCENES[name][1]
    assert len(warnings) == len(expected), f"{name}: {warnings}"
    for fragment, warning in zip(expected, warnings, strict=True):
        assert fragment in warning, f"{name}: {warning}"


def test_channel_means_agree(ours_and_reference):
    name, ours, ref, _ = ours_and_reference
    assert ours.shape == ref.shape
    assert_means_agree(name, ours, ref, _bounds(name)["means_rtol"])


def test_16x16_block_errors_are_noise_sized(ours_and_reference):
    name, ours, ref, _ = ours_and_reference
    assert_blocks_agree(name, ours, ref, _bounds(name)["blocks_mean"], _bounds(name)["blocks_max"])


def test_disks_textures_lie_where_mitsubas_do():
    """The disks' pictures at 8x8 blocks, where a bitmap turned the wrong way round the disk (Mitsuba's image
    row 0 at v = 0, clfarm's at v = 1) shows as a 13 % block (measured) and the right one stays under 2 %."""
    spp, _ = SCENES["disks"]
    result, _ = import_path(FOLDER / "disks.xml", options=Options(spp=spp))
    image, _ = render_frame(validate_scene(result.scene), AssetSource(base_dir=FOLDER))
    assert_blocks_agree("disks", image.rgba[..., :3].astype(np.float64), _reference("disks"), 0.01, 0.04, k=8)


def test_checkerboards_lie_where_mitsubas_do(tmp_path):
    """One checkerboard material on an obj, a ply, a rectangle, a disk and a rectangle turned into a mesh, at 8x8
    blocks: with the OBJ's and the meshed rectangle's v read unturned the checks land swapped and shifted (blocks
    mean 0.029, max 0.27, measured); turned, blocks mean 0.002, max 0.009 at 64 spp."""
    ours, _ = _ours("checkers", tmp_path)
    assert_blocks_agree("checkers", ours, _reference("checkers"), 0.006, 0.04, k=8)
