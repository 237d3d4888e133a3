"""A volume: a 3-D density grid drawn by the ``volume`` integrator.

The grid fills the box ``bounds`` (``min``/``max`` corners, object space, then
the optional ``transform``, as shapes have). Grid value ``g[z, y, x]`` (numpy
index order: x varies fastest in memory, as in raw files) is the sample at
the centre of voxel (x, y, z); between centres the density is trilinear,
and beyond the outermost centres it is clamped to the edge value. The
density the transfer function sees is ``density_scale · g``.

Data: ``file`` (a path relative to the scene file) or ``asset`` (the sha256
of an uploaded file), in ``format``:

* ``npy``   a 3-D numpy array of a real numeric dtype, shape (nz, ny, nx);
* ``raw``   bare voxels, x fastest, with ``dims`` = [nx, ny, nz], ``dtype`` and
            ``byte_order`` (little or big);
* ``nrrd``  an attached-header NRRD file (read with pynrrd), axes x, y, z.

The format is taken from the file's suffix (.npy, .raw, .nrrd) when not given.

Transfer function (density → colour and opacity), one of

* ``{"points": [[d, r, g, b, a], ...]}``: piecewise-linear control points with
  strictly increasing density ``d``; ``r g b`` is linear RGB (not premultiplied);
* ``{"colormap": "viridis", "opacity": [[d, a], ...], "range": [lo, hi]}``: a
  named colour map spread over the density range ``range`` (default: from the
  first to the last opacity point), its sRGB colours converted to linear RGB,
  and a piecewise-linear opacity.

Below the first and above the last control point the end values hold. ``a``
is the opacity of a slab of constant density ``d`` that is ``reference_step``
world units thick: a ray segment of length Δs gets the corrected opacity
``α = 1 − (1 − a)^(Δs / reference_step)``, so that the image does not depend
on the marching ``step`` (Beer–Lambert: extinction κ = −ln(1 − a) / reference_step).
The integrator samples the table at 1025 evenly spaced densities between
the first and last control point and interpolates linearly between them.

Compositing is front to back with associated colours (Porter & Duff's "over", 1984):
``C ← C + (1 − α_C)·α·rgb``, ``α_C ← α_C + (1 − α_C)·α``, and the march stops
once ``α_C ≥ early_termination``. Opaque shapes in the scene end the march at
their depth and are composited behind the volume.

``shading`` (optional) lights the colour with Blinn-Phong from the density
gradient (central differences, normal = −∇d turned toward the viewer):
``rgb·ambient + Σ_lights E·(kd·rgb·max(N·L, 0) + ks·max(N·H, 0)^exponent)``,
with ``E = I/d²`` for each point light of the scene, or, when the scene has no
point light, a headlight (``E = 1`` from the eye); this shading is not shadowed.

``shadows`` (default true): the light an opaque surface receives from next-event
estimation passes through the volume, times its transmittance ``Π (1 − α_k)``
over the marching segments along the shadow ray (sampled at their midpoints),
so a volume casts shadows on the surfaces; false lets the light through.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import Discriminator, Field, Tag, ValidationInfo, model_validator

from .limits import limits_of
from .transforms import Transform, compose
from .types import ContractModel, Sha256, Vec3, external_format

# A ray may take at most this many steps through the bounds (diagonal / step):
# a guard against a tiny step that would keep a worker on one tile for hours.
MAX_STEPS_PER_RAY = 65536

# The integrator's transfer table size: 2^k + 1 entries, so control points at
# multiples of (last − first) / 1024 of the range are represented exactly.
TRANSFER_TABLE_SIZE = 1025

RAW_DTYPES = ("uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64")

# Named colour maps: evenly spaced sRGB stops (the published 5- to 9-class
# samplings of each map), interpolated linearly in linear RGB.
COLORMAPS: dict[str, tuple[str, ...]] = {
    "gray": ("#000000", "#ffffff"),
    "viridis": ("#440154", "#472d7b", "#3b528b", "#2c728e", "#21918c", "#28ae80", "#5ec962", "#addc30", "#fde725"),
    "magma": ("#000004", "#1c1044", "#4f127b", "#812581", "#b5367a", "#e55064", "#fb8761", "#fec287", "#fcfdbf"),
    "inferno": ("#000004", "#1f0c48", "#550f6d", "#88226a", "#ba3655", "#e35933", "#f98e09", "#f9cb35", "#fcffa4"),
    "plasma": ("#0d0887", "#4c02a1", "#7e03a8", "#a92395", "#cc4778", "#e56b5d", "#f89441", "#fdc328", "#f0f921"),
    "hot": ("#000000", "#e60000", "#ffd200", "#ffffff"),
    "bone": ("#000000", "#545474", "#a8c6c6", "#ffffff"),
}


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def colormap_stops(name: str) -> np.ndarray:
    """(k, 3) linear-RGB colours of the named map at evenly spaced positions 0..1."""
    hexes = COLORMAPS[name]
    srgb = np.array([[int(h[i : i + 2], 16) / 255.0 for i in (1, 3, 5)] for h in hexes])
    return srgb_to_linear(srgb)


def _increasing(name: str, densities: list[float]) -> None:
    for i in range(1, len(densities)):
        if not densities[i] > densities[i - 1]:
            raise ValueError(f"{name}[{i}]: density must increase ({densities[i]:g} after {densities[i - 1]:g})")


class PointsTransfer(ContractModel):
    points: list[tuple[float, float, float, float, float]] = Field(
        min_length=2, description="[density, r, g, b, a] control points, density strictly increasing"
    )

    @model_validator(mode="after")
    def _check(self) -> PointsTransfer:
        _increasing("points", [p[0] for p in self.points])
        for i, p in enumerate(self.points):
            if min(p[1:4]) < 0.0:
                raise ValueError(f"points[{i}]: r, g, b must be >= 0")
            if not 0.0 <= p[4] <= 1.0:
                raise ValueError(f"points[{i}]: opacity a must be in [0, 1] (got {p[4]:g})")
        return self

    def control_points(self) -> np.ndarray:
        return np.asarray(self.points, np.float64)


class ColormapTransfer(ContractModel):
    colormap: Literal["gray", "viridis", "magma", "inferno", "plasma", "hot", "bone"] = Field(
        description="named colour map: its sRGB stops, converted to linear RGB, spread over `range`"
    )
    opacity: list[tuple[float, float]] = Field(min_length=2, description="[density, a] points, density increasing")
    range: tuple[float, float] | None = Field(default=None, description="densities the colour map spans")

    @model_validator(mode="after")
    def _check(self) -> ColormapTransfer:
        _increasing("opacity", [p[0] for p in self.opacity])
        for i, p in enumerate(self.opacity):
            if not 0.0 <= p[1] <= 1.0:
                raise ValueError(f"opacity[{i}]: opacity a must be in [0, 1] (got {p[1]:g})")
        if self.range is not None and not self.range[1] > self.range[0]:
            raise ValueError("range: the upper density must be greater than the lower")
        return self

    def control_points(self) -> np.ndarray:
        """The same function as [d, r, g, b, a] points: breakpoints of colour and opacity merged."""
        lo, hi = self.range if self.range is not None else (self.opacity[0][0], self.opacity[-1][0])
        stops = colormap_stops(self.colormap)
        cd = lo + (hi - lo) * np.linspace(0.0, 1.0, len(stops))
        od = np.array([p[0] for p in self.opacity])
        oa = np.array([p[1] for p in self.opacity])
        d = np.union1d(cd, od)
        rgb = np.stack([np.interp(d, cd, stops[:, c]) for c in range(3)], axis=1)
        return np.column_stack([d, rgb, np.interp(d, od, oa)])


def _transfer_kind(value) -> str | None:
    if isinstance(value, dict):
        keys = [k for k in ("points", "colormap") if k in value]
        return {"points": "point_list", "colormap": "named_map"}[keys[0]] if len(keys) == 1 else None
    if isinstance(value, PointsTransfer):
        return "point_list"
    if isinstance(value, ColormapTransfer):
        return "named_map"
    return None


Transfer = Annotated[
    Annotated[PointsTransfer, Tag("point_list")] | Annotated[ColormapTransfer, Tag("named_map")],
    Discriminator(
        _transfer_kind,
        custom_error_type="transfer_kind",
        custom_error_message="a transfer function has exactly one of points or colormap",
    ),
]


class Bounds(ContractModel):
    min: Vec3 = Field(default=(-1.0, -1.0, -1.0), description="the corner with the smallest coordinates, object space (world units)")
    max: Vec3 = Field(default=(1.0, 1.0, 1.0), description="the corner with the largest coordinates, object space (world units)")

    @model_validator(mode="after")
    def _ordered(self) -> Bounds:
        for i, axis in enumerate("xyz"):
            if self.max[i] <= self.min[i]:
                raise ValueError(f"max: {axis} must be greater than min {axis}")
        return self


class VolumeShading(ContractModel):
    kd: float = Field(default=0.7, ge=0.0, description="diffuse weight")
    ks: float = Field(default=0.2, ge=0.0, description="specular weight")
    exponent: float = Field(default=32.0, ge=1.0, le=100000.0, description="Blinn-Phong shininess")
    ambient: float = Field(default=0.3, ge=0.0, description="unlit share of the colour")


class Volume(ContractModel):
    file: str | None = Field(default=None, max_length=4096, description="grid file, relative to the scene file")
    asset: Sha256 | None = Field(default=None, description="sha256 of an uploaded grid file")
    format: Literal["npy", "raw", "nrrd"] | None = Field(default=None, description="file format of `file` or `asset`")
    dims: tuple[int, int, int] | None = Field(default=None, description="raw only: [nx, ny, nz]")
    dtype: Literal["uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64"] | None = Field(
        default=None, description="raw only: voxel type"
    )
    byte_order: Literal["little", "big"] = Field(default="little", description="raw only")
    bounds: Bounds = Field(default_factory=Bounds, description="object-space box the grid fills")
    transform: Transform | None = Field(default=None, description="object-to-world steps, applied in the order written")
    transfer: Transfer = Field(description="density to colour and opacity: control `points`, or a named `colormap` with `opacity` points")
    step: float = Field(gt=0.0, description="marching step, world units")
    reference_step: float = Field(default=1.0, gt=0.0, description="world length over which opacity a applies")
    density_scale: float = Field(default=1.0, gt=0.0, description="density = density_scale * grid value")
    early_termination: float = Field(default=0.99, gt=0.0, le=1.0, description="stop at this accumulated opacity")
    shading: VolumeShading | None = Field(default=None, description="gradient Blinn-Phong lighting")
    shadows: bool = Field(default=True, description="the volume's opacity shadows the opaque surfaces' light")

    @model_validator(mode="after")
    def _check(self, info: ValidationInfo) -> Volume:
        if (self.file is None) == (self.asset is None):
            raise ValueError("give exactly one of file or asset")
        self.format = external_format(self.file, self.asset, self.format, ("npy", "raw", "nrrd"))  # type: ignore[assignment]
        if self.format == "raw":
            if self.dims is None:
                raise ValueError("dims: is required with format raw ([nx, ny, nz])")
            if self.dtype is None:
                raise ValueError(f"dtype: is required with format raw (one of {', '.join(RAW_DTYPES)})")
        else:
            if self.dims is not None:
                raise ValueError(f"dims: only with format raw ({self.format} files carry their dimensions)")
            if self.dtype is not None:
                raise ValueError(f"dtype: only with format raw ({self.format} files carry their type)")
        if self.dims is not None:
            for i, n in enumerate(self.dims):
                if n < 1:
                    raise ValueError(f"dims[{i}]: must be >= 1")
            check_voxel_count(self.dims, limits_of(info).max_volume_voxels, "dims")
        diag = self.world_diagonal()
        if diag / self.step > MAX_STEPS_PER_RAY:
            raise ValueError(
                f"step: {self.step:g} makes {diag / self.step:.0f} steps across the bounds' diagonal "
                f"({diag:g}), more than {MAX_STEPS_PER_RAY}"
            )
        return self

    # -- derived facts -------------------------------------------------------------
    def matrix(self) -> np.ndarray:
        """Object-to-world 4×4 of the bounds."""
        return compose(self.transform)

    def world_diagonal(self) -> float:
        """The longest chord of the world-space box (its longest body diagonal)."""
        m = self.matrix()[:3, :3]
        size = np.asarray(self.bounds.max) - np.asarray(self.bounds.min)
        signs = np.array([[1, 1, 1], [1, 1, -1], [1, -1, 1], [-1, 1, 1]], np.float64)
        return float(np.linalg.norm((signs * size) @ m.T, axis=1).max())

    def control_points(self) -> np.ndarray:
        """(k, 5) [density, r, g, b, a] of the transfer function, linear RGB."""
        return self.transfer.control_points()


def check_voxel_count(dims, limit: int, field: str) -> None:
    n = math.prod(int(d) for d in dims)
    if n > limit:
        shape = "x".join(str(int(d)) for d in dims)
        raise ValueError(f"{field}: {shape} = {n} voxels exceed the limit max_volume_voxels={limit}")
