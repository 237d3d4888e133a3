"""The film: resolution, tiling, the reconstruction filter and output options.

Reconstruction is the filter-weighted average (pbrt-v4 §8.8)
``I(x, y) = Σ f(x − x_i, y − y_i) L_i / Σ f(x − x_i, y − y_i)``: every
sample is splatted to all pixels whose centres lie within the filter radius
(in pixels), so each tile's result covers its pixels plus a margin of
``ceil(radius)`` pixels, and adding tiles reproduces the untiled image.

Filters (all separable, ``f(x, y) = f1(x)·f1(y)``, zero where |x| or |y|
exceeds the radius; the integrals are what ``tests/test_filters.py`` checks):

* ``box``      f1 = 1                                  ∫∫ f = (2r)²
* ``tent``     f1 = 1 − |x|/r                          ∫∫ f = r²
* ``gaussian`` f1 = max(0, e^{−x²/2σ²} − e^{−r²/2σ²})  ∫ f1 = σ√(2π)·erf(r/(σ√2)) − 2r·e^{−r²/2σ²}
* ``mitchell`` f1 = M_{B,C}(2x/r), the Mitchell–Netravali cubic on [−2, 2]  ∫∫ f = (r/2)²
  (it has negative lobes; pixels where Σ f ≤ 0 fall back to 0).
* ``lanczos``  f1 = sinc(x)·sinc(x/r), sinc(t) = sin(πt)/(πt): Mitsuba's lanczos with r = its ``lobes``
  (negative lobes too; its integral has no closed form: tests/test_filters.py integrates the formula).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, ValidationInfo, model_validator

from .limits import limits_of
from .types import ContractModel

# A filter size below a thousandth of a pixel filters nothing; and one of 1e-300 (allowed by "> 0") squared to 0
# in the filters' constants (ZeroDivisionError in every tile's film, and in bdpt's light image).
MIN_FILTER_SIZE = 1e-3


class BoxFilter(ContractModel):
    type: Literal["box"] = Field(default="box", description="`box`: weight 1 within the radius")
    radius: float = Field(
        default=0.5, ge=MIN_FILTER_SIZE, le=16.0, description="half-width in pixels (0.5: a sample counts for the pixel it falls in only)"
    )


class TentFilter(ContractModel):
    type: Literal["tent"] = Field(default="tent", description="`tent`: weight falling linearly from 1 at the sample to 0 at the radius")
    radius: float = Field(default=1.0, ge=MIN_FILTER_SIZE, le=16.0, description="half-width in pixels")


class GaussianFilter(ContractModel):
    type: Literal["gaussian"] = Field(default="gaussian", description="`gaussian`: a Gaussian shifted down to reach 0 at the radius")
    sigma: float = Field(default=0.5, ge=MIN_FILTER_SIZE, le=16.0, description="standard deviation in pixels")
    radius: float = Field(default=2.0, ge=MIN_FILTER_SIZE, le=16.0, description="half-width in pixels, where the Gaussian is cut off")


class MitchellFilter(ContractModel):
    type: Literal["mitchell"] = Field(default="mitchell", description="`mitchell`: the Mitchell-Netravali cubic (negative lobes)")
    radius: float = Field(
        default=2.0, ge=MIN_FILTER_SIZE, le=16.0, description="half-width in pixels: the cubic's [-2, 2] is stretched onto it"
    )
    b: float = Field(default=1.0 / 3.0, ge=0.0, le=1.0, description="Mitchell-Netravali B")
    c: float = Field(default=1.0 / 3.0, ge=0.0, le=1.0, description="Mitchell-Netravali C")


class LanczosFilter(ContractModel):
    type: Literal["lanczos"] = Field(
        default="lanczos", description="`lanczos`: the Lanczos-windowed sinc, sinc(x)·sinc(x/radius) (negative lobes)"
    )
    radius: float = Field(
        default=3.0, ge=MIN_FILTER_SIZE, le=16.0, description="half-width in pixels: the window's lobes (Mitsuba's `lobes`, default 3)"
    )


Filter = Annotated[BoxFilter | TentFilter | GaussianFilter | MitchellFilter | LanczosFilter, Field(discriminator="type")]


def filter_margin(f) -> int:
    """Pixels a tile's result extends past the tile on each side."""
    return int(math.ceil(f.radius))


class Crop(ContractModel):
    """A pixel rectangle [x0, x1) × [y0, y1) of the film; only it is rendered and stored."""

    x0: int = Field(ge=0, description="first column rendered, in pixels from the left edge")
    y0: int = Field(ge=0, description="first row rendered, in pixels from the top edge")
    x1: int = Field(gt=0, description="the column after the last one rendered (exclusive; at most width)")
    y1: int = Field(gt=0, description="the row after the last one rendered (exclusive; at most height)")

    @model_validator(mode="after")
    def _ordered(self) -> Crop:
        if self.x1 <= self.x0:
            raise ValueError("x1: must be greater than x0")
        if self.y1 <= self.y0:
            raise ValueError("y1: must be greater than y0")
        return self


class Film(ContractModel):
    width: int = Field(ge=1, description="image width in pixels")
    height: int = Field(ge=1, description="image height in pixels")
    tile_size: int = Field(
        default=32,
        ge=4,
        le=1024,
        description="edge in pixels of the square tiles (one farm task each); the last column and row of tiles may be narrower",
    )
    filter: Filter = Field(
        default_factory=GaussianFilter,
        description='the pixel reconstruction filter (sizes in pixels); with `denoise` and no filter given, {"type": "box"}',
    )
    crop: Crop | None = Field(default=None, description="render and store only this pixel rectangle (the EXR's data window)")
    half: bool = Field(default=False, description="store the EXR colour channels as half floats")
    denoise: bool = Field(
        default=False,
        description=(
            "also store the frame denoised by Intel Open Image Denoise (guided by the albedo and normal AOVs) as the EXR channels"
            ' denoised.R/G/B; R G B A stay as rendered. Works best with filter {"type": "box"}, the filter when none is given:'
            " a wider filter spreads each sample's noise over its neighbours, which the denoiser keeps as detail. Needs pyoidn"
            " where the frame is assembled"
        ),
    )

    @model_validator(mode="after")
    def _denoised_box(self) -> Film:
        # the filter the denoiser wants when none is asked for: the default Gaussian spread each sample's
        # noise over its neighbours, which the denoiser kept as detail, and nothing said so (a denoised
        # look at the default film was blotchy; the description above was the only hint)
        if self.denoise and "filter" not in self.model_fields_set:
            self.filter = BoxFilter()
            self.model_fields_set.add("filter")  # (so that a dump of the scene, validated again, is the same scene)
        return self

    @model_validator(mode="after")
    def _check_size(self, info: ValidationInfo) -> Film:
        limits = limits_of(info)
        if self.width > limits.max_width:
            raise ValueError(f"width: {self.width} exceeds the limit max_width={limits.max_width}")
        if self.height > limits.max_height:
            raise ValueError(f"height: {self.height} exceeds the limit max_height={limits.max_height}")
        if self.width * self.height > limits.max_pixels:
            raise ValueError(f"{self.width}x{self.height} pixels exceeds the limit max_pixels={limits.max_pixels}")
        if self.crop is not None and (self.crop.x1 > self.width or self.crop.y1 > self.height):
            raise ValueError("crop: must lie inside the film (x1 <= width, y1 <= height)")
        return self

    def window(self) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1) of the rendered pixels: the crop, or the whole film."""
        if self.crop is None:
            return 0, 0, self.width, self.height
        return self.crop.x0, self.crop.y0, self.crop.x1, self.crop.y1
