"""Textures (service/scene/textures.py, kernels/textures/texture_lookup.cl).

* The device lookup (bilinear and nearest, repeat, scale, one lane or a 16-lane
  packet mixing both filters) equals a float64 numpy reference on random (u, v);
  the sphere's (u, v) equals numpy's arctan2 / arccos form.
* A textured quad that fills the view under a constant environment L = 1 returns
  its reflectance (ρ L, nothing else in the scene): a checkerboard square by
  square, an 8-bit sRGB PNG texel by texel against the IEC 61966-2-1 decoding
  written out here, and the image's top row at v = 1.
* Mirrored inline mesh (u, v) mirror the image; an OBJ's `vt` are read.
* The photon integrator's direct light and the path tracer see the same texture.
* Texture errors name the field.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import kernels
from service.scene import SceneError, validate_scene
from tests.scenes import camera, scene
from worker.render import render_frame

LOOKUP_KERNELS = r"""
#include "textures/texture_lookup.cl"

__kernel void tex_eval(__global const float4* texels, __global const float4* info, __global const float4* levels,
                       __global const int* tex, __global const float4* uvw, __global float4* out) {
    const int base = get_global_id(0) * LANES;
    li_lanes T;
    lf_lanes U, V, W;
    for (int l = 0; l < LANES; ++l) {
        T.a[l] = tex[base + l]; U.a[l] = uvw[base + l].x; V.a[l] = uvw[base + l].y; W.a[l] = uvw[base + l].z;
    }
    const lv3 c = texture_eval(texels, info, levels, T.v, v2(U.v, V.v), W.v);
    lf_lanes R, G, B;
    R.v = c.x; G.v = c.y; B.v = c.z;
    for (int l = 0; l < LANES; ++l) out[base + l] = (float4)(R.a[l], G.a[l], B.a[l], 0.0f);
}

__kernel void sph_uv(__global const float4* n, __global float2* out) {
    const int base = get_global_id(0) * LANES;
    lf_lanes X, Y, Z;
    for (int l = 0; l < LANES; ++l) { X.a[l] = n[base + l].x; Y.a[l] = n[base + l].y; Z.a[l] = n[base + l].z; }
    const lv2 uv = sphere_uv(v3(X.v, Y.v, Z.v));
    lf_lanes U, V;
    U.v = uv.x; V.v = uv.y;
    for (int l = 0; l < LANES; ++l) out[base + l] = (float2)(U.a[l], V.a[l]);
}
"""


@pytest.fixture(scope="module")
def dev():
    from worker.device import default_device

    return default_device()


def run(dev, kernel: str, lanes: int, n: int, inputs: list[np.ndarray], out: np.ndarray) -> np.ndarray:
    import pyopencl as cl

    prog = dev.program(kernels.source_from_text(LOOKUP_KERNELS), (f"-DLANES={lanes}",))
    mf = cl.mem_flags
    bufs = [cl.Buffer(dev.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a)) for a in inputs]
    ob = cl.Buffer(dev.ctx, mf.WRITE_ONLY, out.nbytes)
    cl.Kernel(prog, kernel)(dev.queue, (n // lanes,), None, *bufs, ob)
    cl.enqueue_copy(dev.queue, out, ob)
    return out


def reference_lookup(images, scales, nearest, tex, uv):
    """float64: repeat, then nearest texel or the bilinear blend of the 4 texel centres around."""
    out = np.zeros((len(tex), 3))
    for i, (k, (u, v)) in enumerate(zip(tex, uv, strict=False)):
        img = images[k]
        h, w = img.shape[:2]
        s, t = u * scales[k][0], v * scales[k][1]
        s, t = s - math.floor(s), t - math.floor(t)
        px, py = s * w, (1.0 - t) * h
        if nearest[k]:
            out[i] = img[min(int(py), h - 1), min(int(px), w - 1)]
            continue
        x0, y0 = math.floor(px - 0.5), math.floor(py - 0.5)
        fx, fy = px - 0.5 - x0, py - 0.5 - y0
        x0, y0, x1, y1 = x0 % w, y0 % h, (x0 + 1) % w, (y0 + 1) % h
        top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
        bottom = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
        out[i] = top * (1 - fy) + bottom * fy
    return out


def atlas_of(images, scales, nearest):
    """A TextureAtlas of these float images (rows top first)."""
    from service.scene.textures import ImageTexture
    from worker.texture_atlas import TextureAtlas

    atlas = TextureAtlas()
    for k, img in enumerate(images):
        tex = ImageTexture(file=f"{k}.exr", scale=scales[k], filter="nearest" if nearest[k] else "bilinear")
        atlas.add_decoded(tex, img)  # no file is read
        atlas.add(tex, None, 1 << 30, f"t{k}")
    return atlas.finish()


def lookup(dev, lanes, atlas, tex, uv, width):
    n = len(tex)
    uvw = np.zeros((n, 4), np.float32)
    uvw[:, :2], uvw[:, 2] = uv, width
    out = np.zeros((n, 4), np.float32)
    return run(dev, "tex_eval", lanes, n, [atlas.texels, atlas.info, atlas.levels, tex.astype(np.int32), uvw], out)[:, :3]


@pytest.mark.parametrize("lanes", [1, 16])
def test_lookup_matches_numpy(dev, lanes):
    rng = np.random.default_rng(3)
    images = [rng.random((3, 5, 3)), rng.random((4, 4, 3)), rng.random((1, 7, 3))]
    scales = [(1.0, 1.0), (2.5, 0.75), (3.0, 1.0)]
    nearest = [False, True, False]
    atlas = atlas_of(images, scales, nearest)
    n = 4096
    tex = rng.integers(0, len(images), n).astype(np.int32)  # a packet mixes textures and filters
    uv = rng.uniform(-3, 3, (n, 2)).astype(np.float32)
    got = lookup(dev, lanes, atlas, tex, uv, 0.0)
    want = reference_lookup([i.astype(np.float32).astype(np.float64) for i in images], scales, nearest, tex, uv.astype(np.float64))
    # float32 coordinates: a texel boundary may fall either way for nearest; compare away from them
    px = np.array([(uv[i, 0] * scales[k][0]) % 1.0 * images[k].shape[1] for i, k in enumerate(tex)])
    py = np.array([(1 - (uv[i, 1] * scales[k][1]) % 1.0) * images[k].shape[0] for i, k in enumerate(tex)])
    safe = ~np.array(nearest)[tex] | ((np.abs(px - np.round(px)) > 1e-3) & (np.abs(py - np.round(py)) > 1e-3))
    assert safe.mean() > 0.95
    np.testing.assert_allclose(got[safe], want[safe], atol=2e-5)


def test_mip_levels_are_box_averages():
    from worker.texture_atlas import mip_levels

    rng = np.random.default_rng(5)
    img = rng.random((8, 16, 3)).astype(np.float32)
    levels = mip_levels(img)
    assert [lv.shape[:2] for lv in levels] == [(8, 16), (4, 8), (2, 4), (1, 2), (1, 1)]
    for lv in range(1, len(levels)):
        f = 2**lv
        np.testing.assert_allclose(levels[lv], img.reshape(8 // f if f <= 8 else 1, -1, 16 // f, f, 3).mean(axis=(1, 3)), rtol=1e-5)
    odd = mip_levels(rng.random((5, 3, 3)).astype(np.float32))
    assert [lv.shape[:2] for lv in odd] == [(5, 3), (3, 2), (2, 1), (1, 1)]
    # every level keeps the mean of an even image; the last is its mean
    np.testing.assert_allclose(levels[-1][0, 0], img.reshape(-1, 3).mean(axis=0), rtol=1e-5)


@pytest.mark.parametrize("lanes", [1, 16])
def test_footprint_selects_and_blends_mip_levels(dev, lanes):
    """D = log2(footprint in level-0 texels): D = 2 is level 2's bilinear lookup, D = 1.5
    the mean of levels 1 and 2, D < 0 level 0, D past the top the 1x1 level; a nearest
    texture ignores the footprint."""
    from worker.texture_atlas import mip_levels

    rng = np.random.default_rng(6)
    img = rng.random((16, 16, 3))
    atlas = atlas_of([img, img], [(1.0, 1.0), (1.0, 1.0)], [False, True])
    levels = [lv.astype(np.float64) for lv in mip_levels(img.astype(np.float32))]
    n = 1024
    uv = rng.uniform(0, 1, (n, 2)).astype(np.float32)
    tex0 = np.zeros(n, np.int32)

    def ref(level):
        return reference_lookup([levels[level]], [(1.0, 1.0)], [False], tex0, uv.astype(np.float64))

    np.testing.assert_allclose(lookup(dev, lanes, atlas, tex0, uv, 4.0 / 16), ref(2), atol=2e-4)
    np.testing.assert_allclose(lookup(dev, lanes, atlas, tex0, uv, 2**1.5 / 16), 0.5 * (ref(1) + ref(2)), atol=2e-4)
    np.testing.assert_allclose(lookup(dev, lanes, atlas, tex0, uv, 0.5 / 16), ref(0), atol=2e-5)
    np.testing.assert_allclose(lookup(dev, lanes, atlas, tex0, uv, 100.0), np.broadcast_to(levels[-1][0, 0], (n, 3)), atol=2e-5)
    near = reference_lookup([img], [(1.0, 1.0)], [True], tex0, uv.astype(np.float64))
    np.testing.assert_allclose(lookup(dev, lanes, atlas, np.ones(n, np.int32), uv, 4.0 / 16), near, atol=2e-5)


@pytest.mark.parametrize("lanes", [1, 16])
def test_sphere_uv_matches_numpy(dev, lanes):
    rng = np.random.default_rng(4)
    n = 2048
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:4] = [(0, 1, 0), (0, -1, 0), (0, 0, 1), (-1, 0, 0)]
    n4 = np.zeros((n, 4), np.float32)
    n4[:, :3] = v
    got = run(dev, "sph_uv", lanes, n, [n4], np.zeros((n, 2), np.float32)).astype(np.float64)
    u = 0.5 + np.arctan2(v[:, 0], v[:, 2]) / (2 * np.pi)
    w = np.arccos(np.clip(-v[:, 1], -1, 1)) / np.pi
    du = np.abs(got[:, 0] - u)
    du = np.minimum(du, 1 - du)  # u wraps at the seam
    assert du.max() < 1e-5 and np.abs(got[:, 1] - w).max() < 5e-5
    assert got[1, 1] == pytest.approx(0.0, abs=1e-6) and got[0, 1] == pytest.approx(1.0, abs=1e-6)


# -- renders ------------------------------------------------------------------------------

SIZE = 32
# A rectangle from (-1, -1) to (1, 1) seen from z = 3 with tan(fov/2) = 1/3 fills the view:
# pixel (i, j) sees (u, v) = ((i + 0.5) / SIZE, 1 - (j + 0.5) / SIZE).
CAM = camera((0, 0, 3), (0, 0, 0), fov=2 * math.degrees(math.atan(1 / 3)))
ENV = [{"type": "environment", "radiance": [1, 1, 1]}]


def quad_scene(reflectance, shape=None, spp=32, **kw):
    shape = shape or {"type": "rectangle"}
    return scene(
        [{**shape, "material": {"type": "diffuse", "reflectance": reflectance}}],
        lights=ENV,
        width=SIZE,
        height=SIZE,
        tile_size=16,
        spp=spp,
        max_depth=3,
        cam=CAM,
        **kw,
    )


def render(d, assets=None):
    image, _ = render_frame(validate_scene(d), assets)
    return image.rgba[..., :3].astype(np.float64)


def pixel_uv():
    i = (np.arange(SIZE) + 0.5) / SIZE
    return np.meshgrid(i, 1.0 - i)  # (u, v) of each pixel centre, row 0 at the top


def test_checkerboard_quad_returns_its_reflectance():
    c0, c1 = (0.8, 0.3, 0.1), (0.05, 0.4, 0.9)
    img = render(quad_scene({"type": "checkerboard", "color0": c0, "color1": c1, "checks": [4, 2]}))
    u, v = pixel_uv()
    which = (np.floor(u * 4) + np.floor(v * 2)) % 2  # color0 at (0, 0)
    want = np.where(which[..., None] == 0, c0, c1)
    # pixels whose footprint crosses a square's edge blend both colours
    inner = (np.abs(u * 4 - np.round(u * 4)) > 0.6 / SIZE * 4) & (np.abs(v * 2 - np.round(v * 2)) > 0.6 / SIZE * 2)
    err = np.abs(img - want)[inner]
    assert err.mean() < 0.01 and err.max() < 0.06
    for k in (0, 1):  # each colour's mean, to 1 %
        sel = inner & (which == k)
        np.testing.assert_allclose(img[sel].mean(axis=0), (c0, c1)[k], rtol=0.01)


def srgb_decode(c8: np.ndarray) -> np.ndarray:
    c = c8 / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def write_png(path, texels8: np.ndarray) -> None:
    import OpenImageIO as oiio

    h, w = texels8.shape[:2]
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), oiio.ImageSpec(w, h, 3, oiio.UINT8))
    out.write_image(np.ascontiguousarray(texels8, np.uint8))
    out.close()


@pytest.fixture(scope="module")
def png_texture(tmp_path_factory):
    rng = np.random.default_rng(7)
    texels8 = rng.integers(20, 240, (4, 4, 3)).astype(np.uint8)
    texels8[0] = (250, 10, 10)  # the top row red: v = 1
    path = tmp_path_factory.mktemp("tex") / "grid.png"
    write_png(path, texels8)
    return path, texels8


def test_png_texture_is_decoded_from_srgb_and_row_0_is_the_top(png_texture):
    from worker.assets import AssetSource

    path, texels8 = png_texture
    tex = {"type": "image", "file": path.name, "filter": "nearest"}
    img = render(quad_scene(tex), AssetSource(base_dir=path.parent))
    want = np.repeat(np.repeat(srgb_decode(texels8.astype(np.float64)), SIZE // 4, 0), SIZE // 4, 1)
    edge = np.zeros(SIZE, bool)
    edge[SIZE // 4 - 1 :: SIZE // 4] = edge[SIZE // 4 :: SIZE // 4] = True
    inner = ~edge[:, None] & ~edge[None, :]
    err = np.abs(img - want)[inner]
    assert err.mean() < 0.01 and err.max() < 0.06, err.max()
    assert img[: SIZE // 4, :, 0].mean() > 5 * img[: SIZE // 4, :, 1].mean(), "the top rows are the image's red top row"
    # linear instead of sRGB decoding is a different image
    lin = render(quad_scene({**tex, "colorspace": "linear"}), AssetSource(base_dir=path.parent))
    want_lin = np.repeat(np.repeat(texels8 / 255.0, SIZE // 4, 0), SIZE // 4, 1)
    assert np.abs(lin - want_lin)[inner].mean() < 0.01 < np.abs(lin - want)[inner].mean()


def test_bilinear_is_smooth_and_matches_the_texel_centres(png_texture):
    from worker.assets import AssetSource

    path, texels8 = png_texture
    img = render(quad_scene({"type": "image", "file": path.name}, spp=64), AssetSource(base_dir=path.parent))
    # the reference: the numpy bilinear lookup averaged over each pixel's footprint (8x8 points)
    lin = srgb_decode(texels8.astype(np.float64))
    sub = (np.arange(SIZE * 8) + 0.5) / (SIZE * 8)
    uu, vv = np.meshgrid(sub, 1.0 - sub)
    uv = np.stack([uu.ravel(), vv.ravel()], 1)
    fine = reference_lookup([lin], [(1.0, 1.0)], [False], np.zeros(len(uv), int), uv).reshape(SIZE * 8, SIZE * 8, 3)
    want = fine.reshape(SIZE, 8, SIZE, 8, 3).mean(axis=(1, 3))
    err = np.abs(img - want)
    assert err.mean() < 0.005 and err.max() < 0.03, (err.mean(), err.max())
    nearest = render(quad_scene({"type": "image", "file": path.name, "filter": "nearest"}, spp=64), AssetSource(base_dir=path.parent))
    assert np.abs(np.diff(img, axis=1)).max() < 0.6 * np.abs(np.diff(nearest, axis=1)).max()


def test_mesh_uvs_inline_and_from_an_obj(png_texture, tmp_path):
    from worker.assets import AssetSource

    path, _ = png_texture
    tex = {"type": "image", "file": str(path), "filter": "nearest"}
    quad = {"type": "mesh", "vertices": [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], "indices": [[0, 1, 2], [0, 2, 3]]}
    straight = render(quad_scene(tex, {**quad, "uvs": [[0, 0], [1, 0], [1, 1], [0, 1]]}))
    mirrored = render(quad_scene(tex, {**quad, "uvs": [[1, 0], [0, 0], [0, 1], [1, 1]]}))
    rect = render(quad_scene(tex))
    np.testing.assert_allclose(straight, rect, atol=0.03)
    np.testing.assert_allclose(mirrored[:, ::-1].mean(), straight.mean(), rtol=0.02)
    assert np.abs(mirrored[:, ::-1] - straight).mean() < 0.02 < np.abs(mirrored - straight).mean()
    obj = tmp_path / "quad.obj"
    obj.write_text("v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nvt 1 0\nvt 0 0\nvt 0 1\nvt 1 1\nf 1/1 2/2 3/3 4/4\n")
    from_obj = render(quad_scene(tex, {"type": "mesh", "file": obj.name}), AssetSource(base_dir=tmp_path))
    assert np.abs(from_obj - mirrored).mean() < 0.02


def test_photon_direct_light_sees_the_texture():
    """A point light over a textured quad: the photon integrator's direct light (NEE at
    the gather point) is the path tracer's: ρ(u, v) I cosθ / (π d²)."""
    checker = {"type": "checkerboard", "color0": (0.9, 0.9, 0.9), "color1": (0.1, 0.5, 0.2), "checks": [2, 2]}
    light = [{"type": "point", "position": [0, 0, 1.5], "intensity": [3, 3, 3]}]
    base = scene(
        [{"type": "rectangle", "material": {"type": "diffuse", "reflectance": checker}}],
        lights=light,
        width=SIZE,
        height=SIZE,
        tile_size=16,
        spp=16,
        max_depth=2,
        cam=CAM,
    )
    path = render(base)
    photon = dict(base)
    photon["integrator"] = {"type": "photon", "spp": 16, "max_depth": 2, "photons": 20000, "photon_tasks": 1}
    got = render(photon)
    u, v = pixel_uv()
    x, y = 2 * u - 1, 2 * v - 1
    d2 = x * x + y * y + 1.5**2
    E = 3 * (1.5 / np.sqrt(d2)) / d2
    which = (np.floor(u * 2) + np.floor(v * 2)) % 2
    rho = np.where(which[..., None] == 0, checker["color0"], checker["color1"])
    want = rho * E[..., None] / np.pi
    inner = (np.abs(u - 0.5) > 1.0 / SIZE) & (np.abs(v - 0.5) > 1.0 / SIZE)
    for img in (path, got):
        assert np.abs(img - want)[inner].max() < 0.01 * want.max()


@pytest.mark.parametrize(
    "bad, where",
    [
        ({"type": "image"}, "materials.m.reflectance: give exactly one of file or asset"),
        ({"type": "image", "file": "a.bmp"}, "materials.m.reflectance.file: must end in .png"),
        ({"type": "image", "asset": "0" * 64}, "materials.m.reflectance.format: is required with asset"),
        ({"type": "checkerboard", "checks": [0, 2]}, "materials.m.reflectance.checks[0]: must be >= 1"),
        ({"type": "image", "file": "a.png", "scale": [0, 1]}, "materials.m.reflectance.scale[0]"),
        ({"type": "marble"}, "materials.m.reflectance: must be one of 'image', 'checkerboard'"),
    ],
)
def test_texture_errors_name_the_field(bad, where):
    d = quad_scene(0.5)
    d["materials"] = {"m": {"type": "diffuse", "reflectance": bad}}
    d["shapes"][0]["material"] = "m"
    with pytest.raises(SceneError) as e:
        validate_scene(d)
    assert where in str(e.value), str(e.value)


def test_a_missing_texture_file_is_a_clear_error(tmp_path):
    from worker.assets import AssetError, AssetSource

    with pytest.raises(AssetError, match="nothere.png"):
        render(quad_scene({"type": "image", "file": "nothere.png"}), AssetSource(base_dir=tmp_path))


def test_the_example_texture_is_what_its_script_makes():
    """examples/textures/uv-grid.png is reproducible from make_uv_grid.py, and the
    example that uses it validates with its textures resolved from the repo."""
    import importlib.util

    import OpenImageIO as oiio

    root = Path(__file__).resolve().parents[1] / "examples"
    spec = importlib.util.spec_from_file_location("make_uv_grid", root / "textures" / "make_uv_grid.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    inp = oiio.ImageInput.open(str(root / "textures" / "uv-grid.png"))
    stored = inp.read_image(0, 0, 0, 3, oiio.UINT8)
    inp.close()
    np.testing.assert_array_equal(stored, module.uv_grid())
    sc = validate_scene((root / "textured.json").read_text())
    files = [t.file for _, _, t in sc.textures() if getattr(t, "file", None)]
    assert files and all((root / f).is_file() for f in files)


def test_ray_cones_pick_the_mip_level_of_the_pixel_footprint(tmp_path):
    """A 128x128 random texture over a 32x32 view: 4x4 texels per pixel, so D = 2. One
    sample per pixel then returns about the pixel's mean texel (the footprint's box
    average) instead of one random texel of it: its error against the 4x4 block means is
    a fraction of a nearest lookup's, and both agree on the image's mean."""
    from worker.assets import AssetSource

    rng = np.random.default_rng(8)
    texels8 = rng.integers(0, 256, (128, 128, 3)).astype(np.uint8)
    write_png(tmp_path / "noise.png", texels8)
    lin = srgb_decode(texels8.astype(np.float64))
    blocks = lin.reshape(SIZE, 4, SIZE, 4, 3).mean(axis=(1, 3))
    assets = AssetSource(base_dir=tmp_path)
    mip = render(quad_scene({"type": "image", "file": "noise.png"}, spp=1), assets)
    near = render(quad_scene({"type": "image", "file": "noise.png", "filter": "nearest"}, spp=1), assets)
    mip_err, near_err = np.abs(mip - blocks).mean(), np.abs(near - blocks).mean()
    assert mip_err < 0.4 * near_err, (mip_err, near_err)  # 0.29 here
    assert abs(mip.mean() - near.mean()) < 0.01 and abs(mip.mean() - lin.mean()) < 0.01
