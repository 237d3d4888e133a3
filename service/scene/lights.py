"""Lights that are not shapes. (A shape with ``emission`` is an area light.)

Power units, per light:

* ``point``        an isotropic point source of ``intensity`` I (W·sr⁻¹, linear RGB) at
                   ``position``: irradiance I·cos θ / d² at distance d.
* ``spot``         a point source at ``position`` shining along ``direction`` (or toward
                   ``target``), of ``intensity`` I (W·sr⁻¹) on its axis, scaled by Mitsuba 3's
                   ``spot`` falloff of the angle θ off the axis: 1 for θ ≤ ``beam_width``, then
                   linear in θ down to 0 at ``cutoff_angle``,
                   falloff(θ) = (cutoff − θ) / (cutoff − beam_width); 0 beyond the cutoff.
                   Irradiance I·falloff(θ)·cos α / d² (α the angle of incidence).
* ``directional``  light from infinitely far away (the sun) travelling along
                   ``direction``, of ``irradiance`` E (W·m⁻²) on a plane facing it:
                   E·cos θ on a plane whose normal is θ from the light. With
                   ``angular_radius`` > 0 the light comes from a disk of directions of that
                   half-angle (soft shadows), of uniform radiance E / (π sin² r), so the
                   irradiance facing it is still E.
* ``environment``  light from every direction, seen by every ray that leaves the scene (at
                   most one per scene): a constant ``radiance`` (W·sr⁻¹·m⁻²), or an
                   equirectangular HDR ``file`` / ``asset`` (OpenEXR or Radiance HDR, read with
                   OpenImageIO, linear RGB radiance in W·sr⁻¹·m⁻², times ``scale``). The
                   mapping is Mitsuba 3's: +Y is up (image row 0), the image's left edge
                   (u = 0) looks along −Z, u = ¼ along +X, u = ½ along +Z; ``rotation``
                   turns the map in the world (transform steps that compose to a rotation).
                   The radiance is looked up bilinearly as Mitsuba does (texel (row j,
                   column i) at u = (i + ½)/W, v = j/(H − 1), wrapping around in u); the
                   path tracer samples it by luminance × sin θ with MIS against the BSDF.
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from .transforms import Transform, compose
from .types import ContractModel, Emission, Sha256, Vec3, external_format

ENVMAP_FORMATS = ("exr", "hdr")


class PointLight(ContractModel):
    type: Literal["point"] = Field(default="point", description="`point`: an isotropic point source")
    position: Vec3 = Field(description="position in world space (world units)")
    intensity: Emission = Field(description="radiant intensity in W·sr⁻¹, linear RGB: irradiance I·cos θ / d² at distance d")


def _unit(v, name: str, why: str = "must be a non-zero vector") -> np.ndarray:
    a = np.asarray(v, np.float64)
    n = float(np.linalg.norm(a))
    if not n > 1e-12:
        raise ValueError(f"{name}: {why}")
    return a / n


class SpotLight(ContractModel):
    type: Literal["spot"] = Field(default="spot", description="`spot`: a point source shining into a cone")
    position: Vec3 = Field(description="position in world space (world units)")
    direction: Vec3 | None = Field(default=None, description="the cone's axis (any length); give this or `target`")
    target: Vec3 | None = Field(default=None, description="a point on the cone's axis (world units); give this or `direction`")
    intensity: Emission = Field(
        description="radiant intensity on the axis in W·sr⁻¹, linear RGB: irradiance I·falloff(θ)·cos α / d² at distance d"
    )
    cutoff_angle: float = Field(
        default=20.0, gt=0.0, le=90.0, description="degrees between the axis and the cone's edge, where the light falls to 0 (Mitsuba's)"
    )
    beam_width: float | None = Field(
        default=None,
        gt=0.0,
        description="degrees off the axis within which the intensity is full, then falling linearly in angle to 0 at "
        "`cutoff_angle` (Mitsuba's; default ¾ of `cutoff_angle`); at most `cutoff_angle`",
    )

    @model_validator(mode="after")
    def _check(self) -> SpotLight:
        if (self.direction is None) == (self.target is None):
            raise ValueError("give exactly one of direction or target")
        if self.beam_width is not None and self.beam_width > self.cutoff_angle:
            raise ValueError("beam_width: must be at most cutoff_angle")
        self.axis()  # a zero direction or a target at the position
        return self

    def axis(self) -> np.ndarray:
        if self.direction is not None:
            return _unit(self.direction, "direction")
        return _unit(np.asarray(self.target, np.float64) - np.asarray(self.position, np.float64), "target", "must differ from position")

    def beam(self) -> float:
        return self.beam_width if self.beam_width is not None else 0.75 * self.cutoff_angle


class DirectionalLight(ContractModel):
    type: Literal["directional"] = Field(default="directional", description="`directional`: light from far away (the sun)")
    direction: Vec3 = Field(description="the direction the light travels (from the sun toward the scene; any length)")
    irradiance: Emission = Field(description="irradiance in W·m⁻², linear RGB, on a plane facing the light: E·cos θ on one θ away")
    angular_radius: float = Field(
        default=0.0,
        ge=0.0,
        le=45.0,
        description="half-angle in degrees of the disk of directions the light comes from (the sun's is about 0.27): "
        "soft shadows; 0 is a single direction (hard shadows)",
    )

    @model_validator(mode="after")
    def _check(self) -> DirectionalLight:
        _unit(self.direction, "direction")
        return self

    def axis(self) -> np.ndarray:
        return _unit(self.direction, "direction")


class EnvironmentLight(ContractModel):
    type: Literal["environment"] = Field(default="environment", description="`environment`: light from every direction")
    radiance: Emission | None = Field(
        default=None,
        description="constant radiance in W·sr⁻¹·m⁻², linear RGB, arriving from every direction (seen by every ray that "
        "leaves the scene); give this or an image (`file` or `asset`)",
    )
    file: str | None = Field(
        default=None,
        max_length=4096,
        description="equirectangular HDR image (OpenEXR or Radiance .hdr) of linear-RGB radiance in W·sr⁻¹·m⁻², "
        "relative to the scene file",
    )
    asset: Sha256 | None = Field(default=None, description="sha256 of an uploaded equirectangular HDR image asset")
    format: Literal["exr", "hdr"] | None = Field(
        default=None, description="file format of `file` or `asset` (from the file name when omitted)"
    )
    scale: float = Field(default=1.0, gt=0.0, le=1.0e9, description="factor on the image's radiance (dimensionless)")
    rotation: Transform | None = Field(
        default=None,
        description="turns the map in the world: transform steps (rotate_x / rotate_y / rotate_z in degrees, or a matrix) "
        "that compose to a rotation; by default +Y is up and the image's left edge looks along −Z",
    )

    @model_validator(mode="after")
    def _one_source(self) -> EnvironmentLight:
        image = self.file is not None or self.asset is not None
        if self.file is not None and self.asset is not None:
            raise ValueError("give one of file or asset, not both")
        if image == (self.radiance is not None):
            raise ValueError("give exactly one of radiance or an image (file or asset)")
        if image:
            self.format = external_format(self.file, self.asset, self.format, ENVMAP_FORMATS)  # type: ignore[assignment]
        elif self.rotation is not None:
            raise ValueError("rotation: turns an image; a constant radiance has none")
        m = self.rotation_matrix()
        if not (np.allclose(m @ m.T, np.eye(3), atol=1e-6) and np.linalg.det(m) > 0.0):
            raise ValueError("rotation: the steps must compose to a rotation (orthonormal, determinant 1)")
        if self.rotation is not None and not np.allclose(compose(self.rotation)[:3, 3], 0.0):
            raise ValueError("rotation: the steps must compose to a rotation (no translation)")
        return self

    @property
    def has_image(self) -> bool:
        return self.file is not None or self.asset is not None

    def rotation_matrix(self) -> np.ndarray:
        """The map's to_world rotation (3×3)."""
        return compose(self.rotation)[:3, :3]


Light = Annotated[PointLight | SpotLight | DirectionalLight | EnvironmentLight, Field(discriminator="type")]

__all__ = ["ENVMAP_FORMATS", "DirectionalLight", "EnvironmentLight", "Light", "PointLight", "SpotLight"]
