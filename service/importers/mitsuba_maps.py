"""Mitsuba's surface maps → clfarm's: textured roughness, ``normalmap``, ``mask``.

* A textured ``alpha`` (roughconductor, roughdielectric, roughplastic) is Mitsuba's
  GGX α per point; clfarm's ``roughness_texture`` holds the perceptual r with α = r².
  A ``checkerboard`` becomes a checkerboard of √α (exact: both are unfiltered; its
  colours swapped: Mitsuba's one-channel lookup ``eval_1`` swaps them, `scalar_checks`); a
  ``bitmap`` is evaluated as Mitsuba does (8-bit and 16-bit images sRGB-decoded
  unless ``raw``, an RGB image's luminance) and written as a one-channel float EXR
  of √α beside the scene (`sqrt_alpha_exr`): exact at the texels, and with
  ``filter_type nearest`` everywhere; a bilinear lookup interpolates √α where
  Mitsuba interpolates α (warning). α is clamped to clfarm's [1e-4, 1].
* ``normalmap``: its ``normalmap`` texture → the nested material's ``normal_map``
  (2·texel − 1 in the frame (dp/du, N × dp/du, N) in both; see `normal_map`).
* ``mask``: its ``opacity`` → ``opacity`` cut at 0.5 (a checkerboard's colours swapped,
  as an alpha's: `scalar_checks`; Mitsuba blends stochastically:
  exact where the opacity is 0 or 1; warning otherwise); a constant opacity
  decides once (opaque, or cut out everywhere).
"""

from __future__ import annotations

import os
import tempfile

import numpy as np

from ..imagefiles import write_image_bands
from .errors import ImportRefused
from .mitsuba_objects import Obj

LUMINANCE = np.array([0.212671, 0.715160, 0.072169])  # Mitsuba's luminance() of linear sRGB
ALPHA_RANGE = (1e-4, 1.0)
CUT_OUT = {"type": "checkerboard", "color0": [0.0, 0.0, 0.0], "color1": [0.0, 0.0, 0.0], "checks": [1, 1]}
HDR_EXTENSIONS = (".exr", ".hdr")


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


BAND_TEXELS = 1 << 18
"""Texels `sqrt_alpha_exr` and the envmap's mean decode and convert at once (~30 MiB of float64 and the
sRGB curve's temporaries): the image is never whole in memory. Its whole decode (in its stored type) and
float64 result took 0.7 GB at 64M texels; before that, a whole-image float64 RGB copy (and the sRGB
curve's temporaries) took a REST import to 3.4 GiB for a 105 KB PNG of 6000×6000 zeros."""


def image_row_bands(inp, spec, channels: int, fmt):
    """(first row, (rows, width, channels) pixels in OpenImageIO type `fmt`) of each band of about
    `BAND_TEXELS` texels of an open image (whole tile rows where it is tiled), top to bottom; ValueError at
    a band the decoder cannot read (a truncated file fails there, with only that band decoded)."""
    step = max(1, BAND_TEXELS // spec.width)
    if spec.tile_width > 0:
        step = max(1, step // spec.tile_height) * spec.tile_height
    for y in range(spec.y, spec.y + spec.height, step):
        y1 = min(y + step, spec.y + spec.height)
        if spec.tile_width > 0:
            px = inp.read_tiles(0, 0, spec.x, spec.x + spec.width, y, y1, spec.z, spec.z + max(1, spec.depth), 0, channels, fmt)
        else:
            px = inp.read_scanlines(0, 0, y, y1, spec.z, 0, channels, fmt)
        if px is None or inp.has_error or np.size(px) != (y1 - y) * spec.width * channels:
            raise ValueError(f"cannot decode the image: {inp.geterror() or 'unknown error'}")
        yield y - spec.y, np.asarray(px).reshape(y1 - y, spec.width, channels)


def mitsuba_scalar_bands(inp, spec, raw: bool):
    """(first row, (rows, width) float64) of each band: what Mitsuba's bitmap ``eval_1`` returns at each texel.

    8- and 16-bit texels are read in their stored type and divided exactly (a float32 read would round k/255
    first), sRGB-decoded unless ``raw``; an RGB image's luminance; alpha dropped (RGBA → RGB, YA → Y)."""
    import OpenImageIO as oiio

    channels = 3 if spec.nchannels >= 3 else 1
    top = {oiio.UINT8: 255.0, oiio.UINT16: 65535.0}.get(spec.format.basetype)
    for y, px in image_row_bands(inp, spec, channels, spec.format.basetype if top is not None else oiio.FLOAT):
        colour = px.astype(np.float64)
        if top is not None:
            colour /= top
            if not raw:
                colour = srgb_to_linear(colour)
        yield y, colour @ LUMINANCE if channels == 3 else colour[..., 0]


def sqrt_alpha_exr(data: bytes, ext: str, raw: bool, max_texels: int | None = None) -> bytes:
    """A one-channel float EXR of √α, α the Mitsuba alpha texture's value per texel (clamped to [1e-4, 1]).

    An image past ``max_texels`` (the header's width × height) is a ValueError before a texel is decoded;
    the others are decoded, converted and written a band of rows at a time (`mitsuba_scalar_bands`)."""
    import OpenImageIO as oiio

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "texture" + ext)
        with open(path, "wb") as f:
            f.write(data)
        inp = oiio.ImageInput.open(path)
        if inp is None:
            raise ValueError(oiio.geterror())
        target = os.path.join(tmp, "roughness.exr")
        try:
            spec = inp.spec()
            if max_texels is not None and spec.width * spec.height > max_texels:
                raise ValueError(
                    f"the image is {spec.width}x{spec.height} = {spec.width * spec.height} texels, "
                    f"more than the limit max_texture_texels={max_texels}"
                )
            # (service.imagefiles checks every write and the file read back whole after the close: a full disk is an
            # OSError naming the file, not a short EXR taken at its word)
            write_image_bands(
                target,
                oiio.ImageSpec(spec.width, spec.height, 1, oiio.FLOAT),
                (
                    (y, np.ascontiguousarray(np.sqrt(np.clip(alpha, *ALPHA_RANGE, out=alpha), out=alpha).astype(np.float32)[..., None]))
                    for y, alpha in mitsuba_scalar_bands(inp, spec, raw)
                ),
            )
        finally:
            inp.close()
        with open(target, "rb") as f:
            return f.read()


def roughness_texture(tex: Obj, ctx, texture) -> dict:
    """clfarm's ``roughness_texture`` of a Mitsuba alpha texture (``texture(obj, ctx)`` maps the plain ones)."""
    plain = texture(tex, ctx)
    if tex.type == "checkerboard":
        c0, c1 = scalar_checks(plain)
        plain.update(color0=[_sqrt_alpha(c) for c in c0], color1=[_sqrt_alpha(c) for c in c1])
        return plain
    uri = tex.get("filename", None, ("string",))
    ext = os.path.splitext(str(uri))[1].lower()
    raw = bool(tex.get("raw", False, ("boolean",)))
    # one derived image per decoding: the same file as a raw alpha and an sRGB one are two images (bench/scene_fuzz.py
    # round 9, 9097: both read the first one's, a rough disk and a rough prism sharing rough.png, blocks 3.4x the noise)
    suffix = "sqrt-alpha-raw.exr" if raw else "sqrt-alpha.exr"
    name = ctx.derive_file(uri, tex.label(), suffix, lambda data: sqrt_alpha_exr(data, ext, raw, ctx.max_texels))
    if plain["filter"] != "nearest":
        ctx.warn(tex, "a bilinear alpha texture: clfarm interpolates √α between texels where Mitsuba interpolates α (equal at texels)")
    return dict(plain, file=name, colorspace="linear")


def scalar_checks(out: dict) -> tuple[list[float], list[float]]:
    """(color0, color1) of clfarm's checkerboard that holds what Mitsuba's ``eval_1`` (the one-channel lookup that
    an ``alpha`` and a mask's ``opacity`` take) returns for the Mitsuba checkerboard ``out`` was imported from.

    Mitsuba 3.9.1's checkerboard ``eval_1`` returns color1 where its ``eval`` (a reflectance's RGB lookup) returns
    color0, and the other way round: probed at the four quarter points, (¼, ¼) gives color0 by ``eval`` and color1
    by ``eval_1``. ``out`` is placed for ``eval`` (a reflectance's mapping), so the one-channel lookups swap
    the colours, each the luminance (eval_1 of a colour). Scene 3054 of bench/scene_fuzz.py (a checkerboard alpha):
    +0.8-2.1 % in the means before; a roughness checkerboard alone on the OBJ 1.71× Mitsuba's mean."""
    return _grey(out["color1"]), _grey(out["color0"])


def _grey(rgb: list[float]) -> list[float]:
    return [float(np.dot(LUMINANCE, rgb))] * 3  # eval_1 of a colour: its luminance


def _sqrt_alpha(a: float) -> float:
    return float(np.sqrt(min(max(a, ALPHA_RANGE[0]), ALPHA_RANGE[1])))


def data_texture(tex: Obj, ctx, texture) -> dict:
    """A texture read as numbers (a normal map): Mitsuba decodes an integer image's sRGB unless ``raw``."""
    out = texture(tex, ctx)
    if out["type"] == "image":
        raw = bool(tex.get("raw", False, ("boolean",)))
        hdr = os.path.splitext(out["file"])[1].lower() in HDR_EXTENSIONS
        out["colorspace"] = "linear" if raw or hdr else "srgb"
    return out


def surface(m: dict) -> dict:
    """The material that carries the maps: a two_sided wrapper's bsdf, else the material itself."""
    return m["bsdf"] if m.get("type") == "two_sided" else m


def normal_map(obj: Obj, m: dict, ctx, texture) -> dict:
    """Mitsuba's ``normalmap`` around material m.

    Mitsuba turns 2·texel − 1 into the frame (s, N × s, N), s = dp/du projected off the shading normal,
    as clfarm does with its tangent T (dp/du's direction, MikkTSpace-accumulated per vertex) and, with
    ``normal_bitangent: cross``, B = N × T whatever the uv layout (clfarm's default B = w (N × T) flips on a
    mirrored uv island, and on every shape whose v the importer turns for a bitmap's rows); on a curved
    mesh clfarm's per-vertex tangents are smooth where Mitsuba's dp/du is per triangle (warning)."""
    tex = obj.child("texture", "normalmap")
    if tex is None:
        raise ImportRefused(f'{obj.label()}: a normalmap needs <texture name="normalmap">')
    target = surface(m)
    if "normal_map" in target:
        ctx.warn(obj, "a second normal map around the same BSDF: the inner one kept")
        return m
    # Mitsuba's y axis is N × dp/du whatever the uv layout's handedness (and the v the importer turns for a
    # bitmap's rows flips clfarm's): `cross` (bench/scene_fuzz.py round 5: every PLY's normal map tilted the wrong way)
    target["normal_map"], target["normal_bitangent"] = data_texture(tex, ctx, texture), "cross"
    if m.get("type") == "two_sided" and "back" in m and "normal_map" not in m["back"]:
        m["back"]["normal_map"], m["back"]["normal_bitangent"] = target["normal_map"], "cross"  # both faces' frames turn
    ctx.warn(
        obj,
        "the tangent frame: clfarm's per-vertex tangents (MikkTSpace convention) where Mitsuba uses each triangle's "
        "dp/du; the same on flat faces",
    )
    return m


def mask(obj: Obj, m: dict, ctx, texture, number) -> dict:
    """Mitsuba's ``mask`` around material m: its opacity as clfarm's cut-out at 0.5."""
    target = surface(m)
    tex = obj.child("texture", "opacity")
    if tex is None:
        opacity = number(obj, "opacity", 0.5)
        ctx.warn(obj, f"a constant opacity {opacity:g}: rendered {'opaque' if opacity >= 0.5 else 'cut out'} (no partial transparency)")
        if opacity < 0.5:
            target["opacity"] = dict(CUT_OUT)
        return m
    out = texture(tex, ctx)
    if out.pop("wrap", "repeat") != "repeat" or out.pop("offset", None) is not None:
        ctx.warn(tex, "the mask repeats outside [0, 1] and ignores to_uv's translation (clfarm's alpha masks take a scale only)")
    if out["type"] == "image":
        out["colorspace"] = "linear"
    else:
        c0, c1 = scalar_checks(out)
        out.update(color0=c0, color1=c1)
    target["opacity"], target["alpha_cutoff"] = out, 0.5
    ctx.warn(
        obj,
        "opacity cut out below 0.5 (Mitsuba's mask blends stochastically: the same where the opacity is 0 or 1); "
        "clfarm reads an image's alpha channel (else its first channel) where Mitsuba reads its RGB luminance. "
        "Mitsuba 3.9.1's path tracer also tests shadow rays against the whole shape (a cut-out casts the shape's full "
        "shadow of point, spot and directional lights) and counts each crossing of a hole against max_depth; "
        "clfarm's holes are not there for any ray",
    )
    return m
