"""Texture wrap modes and offsets (service/scene/textures.py ``wrap``, ``offset``; kernels/textures/texture_lookup.cl).

The device lookup of images with every pair of (u, v) wrap modes (repeat, mirror, clamp), nearest
and bilinear, scaled and offset, equals a float64 numpy brute force on random (u, v) far outside
[0, 1]: the brute force builds the mirrored / clamped / repeated texel lattice explicitly (texel
index i → its image texel) and blends the four lattice texels around the point, so it does not
share the kernel's fold-then-clamp shortcut. Checked in one lane and in a 16-lane packet that
mixes textures, filters and modes.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from service.scene import validate_scene
from tests.test_textures import run
from worker.render import render_frame

MODES = ("repeat", "mirror", "clamp")


@pytest.fixture(scope="module")
def dev():
    from worker.device import default_device

    return default_device()


def lattice(i: int, n: int, mode: str) -> int:
    """The image texel of the infinite lattice's texel i (glTF / OpenGL's definitions)."""
    if mode == "repeat":
        return i % n
    if mode == "clamp":
        return min(max(i, 0), n - 1)
    k = i % (2 * n)  # mirrored repeat: 0..n-1 forward, then n-1..0
    return k if k < n else 2 * n - 1 - k


def brute_force(img: np.ndarray, tex, s: float, t: float) -> np.ndarray:
    """float64: the texel (nearest) or bilinear blend on the lattice at texture coordinate (s, t)
    (before wrapping), row 0 the top (t = 1)."""
    h, w = img.shape[:2]
    mu, mv = tex.wrap_modes()
    px, py = s * w, (1.0 - t) * h  # lattice coordinates: x right, y down from t = 1
    if tex.filter == "nearest":
        if mu == "clamp":
            px = min(max(px, 0.0), w - 1e-9)
        if mv == "clamp":
            py = min(max(py, 0.0), h - 1e-9)
        return img[lattice(math.floor(py), h, mv), lattice(math.floor(px), w, mu)]
    x0, y0 = math.floor(px - 0.5), math.floor(py - 0.5)
    fx, fy = px - 0.5 - x0, py - 0.5 - y0
    if mu == "clamp" and not 0.0 <= s <= 1.0:  # clamp the point first: its blend is the edge texel
        x0, fx = (-1, 1.0) if s < 0.0 else (w - 1, 0.0)
    if mv == "clamp" and not 0.0 <= t <= 1.0:
        y0, fy = (-1, 1.0) if t > 1.0 else (h - 1, 0.0)

    def texel(x, y):
        return img[lattice(y, h, mv), lattice(x, w, mu)]

    top = texel(x0, y0) * (1 - fx) + texel(x0 + 1, y0) * fx
    bottom = texel(x0, y0 + 1) * (1 - fx) + texel(x0 + 1, y0 + 1) * fx
    return top * (1 - fy) + bottom * fy


def atlas_and_textures(rng):
    from service.scene.textures import ImageTexture
    from worker.texture_atlas import TextureAtlas

    atlas, textures, images = TextureAtlas(), [], []
    for k, (mu, mv, filt) in enumerate(itertools.product(MODES, MODES, ("nearest", "bilinear"))):
        img = rng.random((int(rng.integers(1, 6)), int(rng.integers(2, 7)), 3)).astype(np.float32)
        tex = ImageTexture(
            file=f"{k}.exr", scale=(float(rng.uniform(0.5, 3)), float(rng.uniform(0.5, 3))),
            offset=(float(rng.uniform(-2, 2)), float(rng.uniform(-2, 2))), filter=filt, wrap=(mu, mv),
        )  # fmt: skip
        atlas.add_decoded(tex, img)
        atlas.add(tex, None, 1 << 30, f"t{k}")
        textures.append(tex)
        images.append(img.astype(np.float64))
    return atlas.finish(), textures, images


@pytest.mark.parametrize("lanes", [1, 16])
def test_wrap_modes_match_the_lattice_brute_force(dev, lanes):
    rng = np.random.default_rng(12)
    atlas, textures, images = atlas_and_textures(rng)
    n = 16 * 256
    tex = rng.integers(0, len(textures), n).astype(np.int32)
    uv = rng.uniform(-3, 3, (n, 2)).astype(np.float32)
    uvw = np.zeros((n, 4), np.float32)
    uvw[:, :2] = uv
    got = run(dev, "tex_eval", lanes, n, [atlas.texels, atlas.info, atlas.levels, tex, uvw], np.zeros((n, 4), np.float32))[:, :3]
    want, safe = np.zeros((n, 3)), np.ones(n, bool)
    for i, k in enumerate(tex):
        t = textures[k]
        s_, t_ = float(uv[i, 0]) * t.scale[0] + t.offset[0], float(uv[i, 1]) * t.scale[1] + t.offset[1]
        want[i] = brute_force(images[k], t, s_, t_)
        # float32 coordinates: a texel edge (nearest) may fall either way; compare away from edges
        h, w = images[k].shape[:2]
        px, py = s_ * w, t_ * h
        safe[i] = t.filter == "bilinear" or (abs(px - round(px)) > 1e-3 and abs(py - round(py)) > 1e-3)
    assert safe.mean() > 0.9
    np.testing.assert_allclose(got[safe], want[safe], atol=3e-5)
    # every mode pair and filter is exercised, and the modes differ from each other out there
    assert len(set(tex.tolist())) == len(textures)
    outside = (np.abs(uv) > 1.5).any(axis=1)
    assert outside.sum() > n // 3


def test_modes_differ_outside_the_unit_square(dev):
    """Sanity of the test itself: at s = 1.25 the three modes read three different texels."""
    from service.scene.textures import ImageTexture

    img = np.arange(4, dtype=np.float64)[None, :, None].repeat(3, axis=2)
    got = {m: brute_force(img, ImageTexture(file="a.exr", filter="nearest", wrap=m), 1.25 + 1e-6 / 4, 0.5)[0] for m in MODES}
    assert got == {"repeat": 1.0, "mirror": 2.0, "clamp": 3.0}


@pytest.mark.parametrize(
    ("bad", "where"),
    [
        ({"wrap": "border"}, "materials.m.reflectance.wrap"),
        ({"wrap": ["repeat"]}, "materials.m.reflectance.wrap"),
        ({"wrap": ["clamp", "mirror", "repeat"]}, "materials.m.reflectance.wrap"),
        ({"offset": [0.0, 2.0e6]}, "materials.m.reflectance.offset[1]"),
    ],
)
def test_bad_wrap_or_offset_names_the_field(bad, where):
    from service.scene import SceneError, validate_scene
    from tests.scenes import scene

    doc = scene(
        [{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m"}],
        materials={"m": {"type": "diffuse", "reflectance": {"type": "image", "file": "a.png", **bad}}},
    )
    with pytest.raises(SceneError) as e:
        validate_scene(doc)
    assert where in str(e.value), str(e.value)


@pytest.mark.parametrize("extra", [{"wrap": "clamp"}, {"offset": [0.5, 0.0]}])
def test_an_alpha_mask_refuses_wrap_and_offset(extra):
    """The intersection core's alpha masks repeat and take no offset: said, not silently ignored."""
    from service.scene import SceneError, validate_scene
    from tests.scenes import scene

    doc = scene(
        [{"type": "rectangle", "material": "m"}],
        materials={"m": {"type": "diffuse", "opacity": {"type": "image", "file": "a.png", **extra}}},
    )
    with pytest.raises(SceneError) as e:
        validate_scene(doc)
    assert "materials.m.opacity" in str(e.value) and "alpha mask repeats" in str(e.value), str(e.value)


@pytest.mark.parametrize("lanes", [1, 16])
def test_non_finite_or_huge_uv_and_footprint_never_read_outside_the_image(dev, lanes):
    """(u, v) or a footprint that is NaN, inf or past float32's integers (a mesh's uvs of 1e30, a
    footprint of inf * 0) gave a NaN texel coordinate, cast to any int: reads outside the texture
    (other textures, other buffers: -8e33 in a rendered pixel, a different value each run). Every
    lookup of each mode and filter, mipmapped, now lies within its own image's texel values,
    between neighbours in the atlas that hold values no image of the test has."""
    from service.scene.textures import ImageTexture
    from worker.texture_atlas import TextureAtlas

    rng = np.random.default_rng(3)
    atlas, modes = TextureAtlas(), list(itertools.product(MODES, ("nearest", "bilinear")))
    walls = ImageTexture(file="wall.exr")
    atlas.add_decoded(walls, np.full((8, 8, 3), -1e6, np.float32))
    atlas.add(walls, None, 1 << 30, "wall-before")
    for k, (mode, filt) in enumerate(modes):
        tex = ImageTexture(file=f"{k}.exr", filter=filt, wrap=mode)
        atlas.add_decoded(tex, rng.uniform(0.25, 0.75, (16, 32, 3)).astype(np.float32))  # mip levels too
        atlas.add(tex, None, 1 << 30, f"t{k}")
    after = ImageTexture(file="wall2.exr")
    atlas.add_decoded(after, np.full((8, 8, 3), 1e6, np.float32))
    atlas.add(after, None, 1 << 30, "wall-after")
    atlas = atlas.finish()
    bad = np.array([np.nan, np.inf, -np.inf, 1e30, -1e30, 3e38, -3e38, 1e10, -1e-30, 0.5], np.float32)
    n = 16 * 64
    tex = (1 + rng.integers(0, len(modes), n)).astype(np.int32)
    uvw = np.zeros((n, 4), np.float32)
    uvw[:, 0], uvw[:, 1] = rng.choice(bad, n), rng.choice(bad, n)
    uvw[:, 2] = rng.choice(np.array([np.nan, np.inf, 0.0, 1e30, 1e-3], np.float32), n)
    got = run(dev, "tex_eval", lanes, n, [atlas.texels, atlas.info, atlas.levels, tex, uvw], np.zeros((n, 4), np.float32))[:, :3]
    assert np.isfinite(got).all()
    assert got.min() >= 0.25 - 1e-6 and got.max() <= 0.75 + 1e-6, (got.min(), got.max())


@pytest.mark.parametrize("map_field", ["opacity", "reflectance", "normal_map"])
def test_a_mesh_with_uvs_past_float32_renders_each_surface_map(map_field, tmp_path):
    """An OBJ's vt of 1e300 (finite in float64, as inline uvs of 1e300 were) are inf on the device: the
    alpha mask's lookup (kernels/geometry/alpha_mask.cl) then read outside its buffer and segfaulted the process."""
    from farm_fixtures import tiny_scene

    from service.scene import Limits
    from worker.assets import AssetSource

    grid = Path(__file__).resolve().parent.parent / "examples" / "textures" / "uv-grid.png"
    s = tiny_scene(16, 16, 16, 1)
    s["materials"]["masked"] = {"type": "diffuse", map_field: {"type": "image", "file": str(grid)}}
    (tmp_path / "far-uvs.obj").write_text("v -1 0 0.5\nv 1 0 0.5\nv 0 1.5 0.5\nvt 0 0\nvt 1e300 0\nvt 0 -1e300\nf 1/1 2/2 3/3\n")
    s["shapes"].append({"type": "mesh", "material": "masked", "file": "far-uvs.obj"})
    image, _ = render_frame(validate_scene(json.dumps(s), Limits()), AssetSource(base_dir=tmp_path))
    assert np.isfinite(image.rgba).all() and image.rgba.min() >= 0.0 and image.rgba[..., :3].max() < 100.0


@pytest.mark.parametrize("lanes", [1, 16])
def test_past_a_clamped_edge_every_footprint_reads_the_edge_texels(dev, lanes):
    """Beyond a clamped edge the texture is its edge texels; a wide footprint (a coarse mip level, whose edge texel
    averages texels inside) must not change that. bench/scene_fuzz.py found a clamped bilinear ramp on a floor seen
    at a grazing angle 0.4-0.8 % darker than Mitsuba's (which looks up level 0): now the level-0 brute force."""
    from service.scene.textures import ImageTexture
    from tests.test_textures import run as run_kernel
    from worker.texture_atlas import TextureAtlas

    rng = np.random.default_rng(5)
    img = rng.random((16, 16, 3)).astype(np.float32)
    tex = ImageTexture(file="ramp.exr", filter="bilinear", wrap=("clamp", "repeat"))
    atlas = TextureAtlas()
    atlas.add_decoded(tex, img)
    atlas.add(tex, None, 1 << 30, "t")
    atlas = atlas.finish()
    n = 16 * 16
    uvw = np.zeros((n, 4), np.float32)
    uvw[:, 0] = rng.uniform(1.05, 3.0, n)  # past the right edge (clamped)
    uvw[:, 1] = rng.uniform(0.0, 1.0, n)
    uvw[:, 2] = rng.choice([0.0, 0.1, 0.5, 2.0], n)  # footprints of 0 to 32 texels: mip levels 0 to 4
    got = run_kernel(
        dev, "tex_eval", lanes, n, [atlas.texels, atlas.info, atlas.levels, np.zeros(n, np.int32), uvw], np.zeros((n, 4), np.float32)
    )
    want = np.array([brute_force(img.astype(np.float64), tex, float(u), float(v)) for u, v in uvw[:, :2]])
    np.testing.assert_allclose(got[:, :3], want, atol=3e-5)
    assert (uvw[:, 2] > 0.1).sum() > n // 3  # most lookups would have taken a coarser level
