"""Textures: a reflectance that varies over a surface, looked up by its (u, v).

A material's ``reflectance`` (diffuse) or ``kd`` (Blinn-Phong) is either an RGB
triple or one of these:

* ``image``         an image file: PNG, JPEG, TIFF or OpenEXR, read with
                    OpenImageIO. ``file`` is a path relative to the scene file (the
                    CLI uploads it), ``asset`` the sha256 of an uploaded one.
                    ``colorspace``: ``auto`` (the default) decodes 8- and 16-bit
                    integer images as sRGB and takes float images (EXR) as linear
                    RGB; ``srgb`` and ``linear`` force one. Texels are clamped to
                    [0, 1] (a reflectance cannot exceed 1).
* ``checkerboard``  ``color0`` and ``color1`` in ``checks`` = (nu, nv) squares over
                    the unit (u, v) square; ``color0`` at (0, 0).

Both take ``scale`` = (su, sv) and ``offset`` = (ou, ov): the lookup is at
(su·u + ou, sv·v + ov), repeating outside [0, 1) (``scale: [4, 4]`` tiles an
image four times each way), and ``filter``: ``bilinear`` (the default for images)
or ``nearest`` (the checkerboard's). An image's ``wrap`` says what lies outside
[0, 1) instead, for both axes (``"clamp"``) or each (``["repeat", "mirror"]``, u then
v): ``repeat`` (the default), ``mirror`` (every other repetition reversed: glTF's
MIRRORED_REPEAT, Mitsuba's ``mirror``) or ``clamp`` (the edge texels stretched
outward: CLAMP_TO_EDGE). Bilinear filtering blends across a repeating edge with the
opposite one; a clamped or mirrored edge blends with itself.

A ``bilinear`` texture is mipmapped (Williams 1983, "Pyramidal parametrics"): the level is
D = log2 L, L the width in texels of the pixel's footprint on the surface,
blended linearly between the two nearest levels, each looked up bilinearly.
The footprint is a ray cone's: the pixel's spread angle times the length of the
camera ray and the mirror / glass segments after it, over |cos| at the hit.
Past the first rough bounce (and for photons) the finest level is used. So a
texture seen from far away, or tiled many times, is averaged over each pixel
instead of aliasing; ``nearest`` textures are never averaged. A lookup past a
``clamp`` edge reads the finest level: the texture is its edge texels there, which a
coarser level's edge texel (an average of texels inside) is not.

(u, v) per shape: meshes carry them per vertex (inline ``uvs``, or the OBJ/PLY
file's texture coordinates; a mesh without them has (0, 0) everywhere);
rectangles, quads and each box face run (0, 0) → (1, 1) over their corners in
order; a sphere has u = 0.5 + atan2(n.x, n.z)/(2π) around its y axis and
v = acos(−n.y)/π from its bottom (n: the world-space outward normal); a disk has
Mitsuba's polar (u, v) = (r, φ/2π), r the distance from its centre in radii and
φ = atan2(y, x) in [0, 2π) in its own plane. Image row 0 is the top of the picture
and v = 1, as in OBJ files.

The sum of all image textures' texels is bounded by the limit
``max_texture_texels``.
"""

from __future__ import annotations

from typing import Annotated, Literal, cast

from pydantic import BaseModel, Discriminator, Field, Tag, model_validator

from .types import Albedo, ContractModel, Sha256, external_format

TEXTURE_FORMATS = ("png", "jpg", "jpeg", "tif", "tiff", "exr")
WrapMode = Literal["repeat", "mirror", "clamp"]
UvOffset = tuple[Annotated[float, Field(ge=-1.0e6, le=1.0e6)], Annotated[float, Field(ge=-1.0e6, le=1.0e6)]]
_OFFSET_DESCRIPTION = "(ou, ov): added to the scaled (u, v) before the lookup, (su·u + ou, sv·v + ov)"


class ImageTexture(ContractModel):
    type: Literal["image"] = Field(default="image", description="`image`: an image file (PNG, JPEG, TIFF or OpenEXR)")
    file: str | None = Field(default=None, max_length=4096, description="image path, relative to the scene file")
    asset: Sha256 | None = Field(default=None, description="sha256 of an uploaded image asset")
    format: Literal["png", "jpg", "jpeg", "tif", "tiff", "exr"] | None = Field(
        default=None, description="file format of `file` or `asset` (from the file name when omitted)"
    )
    colorspace: Literal["auto", "srgb", "linear"] = Field(
        default="auto",
        description="auto: 8- and 16-bit integer images are sRGB, float images (EXR) linear RGB; srgb or linear force one",
    )
    scale: tuple[Annotated[float, Field(gt=0.0, le=1.0e6)], Annotated[float, Field(gt=0.0, le=1.0e6)]] = Field(
        default=(1.0, 1.0), description="(su, sv): the lookup is at (su·u, sv·v), repeating outside [0, 1)"
    )
    offset: UvOffset = Field(default=(0.0, 0.0), description=_OFFSET_DESCRIPTION)
    filter: Literal["bilinear", "nearest"] = Field(
        default="bilinear", description="bilinear: mipmapped over the pixel's footprint; nearest: the nearest texel, never averaged"
    )
    wrap: WrapMode | tuple[WrapMode, WrapMode] = Field(
        default="repeat",
        description="outside [0, 1): repeat, mirror (every other repetition reversed) or clamp (the edge texels); "
        "one for both axes, or (u, v)",
    )

    def wrap_modes(self) -> tuple[WrapMode, WrapMode]:
        """The (u, v) wrap modes."""
        if isinstance(self.wrap, str):
            return (self.wrap, self.wrap)
        return cast("tuple[WrapMode, WrapMode]", tuple(self.wrap))

    @model_validator(mode="after")
    def _one_source(self) -> ImageTexture:
        if (self.file is None) == (self.asset is None):
            raise ValueError("give exactly one of file or asset")
        self.format = external_format(self.file, self.asset, self.format, TEXTURE_FORMATS)  # type: ignore[assignment]
        return self


class CheckerTexture(ContractModel):
    type: Literal["checkerboard"] = Field(default="checkerboard", description="`checkerboard`: two alternating colours")
    color0: Albedo = Field(default=(0.8, 0.8, 0.8), description="linear-RGB reflectance of the square at (0, 0) and every other one")
    color1: Albedo = Field(default=(0.2, 0.2, 0.2), description="linear-RGB reflectance of the other squares")
    checks: tuple[Annotated[int, Field(ge=1, le=1_000_000)], Annotated[int, Field(ge=1, le=1_000_000)]] = Field(
        default=(8, 8), description="(nu, nv): squares across the unit (u, v) square"
    )
    scale: tuple[Annotated[float, Field(gt=0.0, le=1.0e6)], Annotated[float, Field(gt=0.0, le=1.0e6)]] = Field(
        default=(1.0, 1.0), description="(su, sv): the lookup is at (su·u, sv·v), repeating outside [0, 1)"
    )
    offset: UvOffset = Field(default=(0.0, 0.0), description=_OFFSET_DESCRIPTION)
    filter: Literal["bilinear", "nearest"] = Field(
        default="nearest", description="nearest: sharp squares; bilinear: mipmapped over the pixel's footprint"
    )

    def wrap_modes(self) -> tuple[WrapMode, WrapMode]:
        """A checkerboard repeats."""
        return ("repeat", "repeat")


Texture = Annotated[ImageTexture | CheckerTexture, Field(discriminator="type")]


def _reflectance_kind(value) -> str:
    if isinstance(value, dict) and "spectrum" in value:  # a reflectance spectrum is an RGB (service.scene.spectra)
        return "rgb"
    return "texture" if isinstance(value, (dict, BaseModel)) else "rgb"


Reflectance = Annotated[Annotated[Albedo, Tag("rgb")] | Annotated[Texture, Tag("texture")], Discriminator(_reflectance_kind)]
"""An RGB reflectance in [0, 1] (or one number: grey, or a reflectance spectrum), or a texture (an object)."""
