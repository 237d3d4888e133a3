"""Lights that are not shapes. (A shape with ``emission`` is an area light.)

* ``point``        an isotropic point source of ``intensity`` (W/sr, linear RGB) at
                   ``position``: irradiance I·cos θ / d² at distance d.
* ``environment``  a constant background radiance seen by every ray that leaves the
                   scene (at most one per scene).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from .types import RGB, ContractModel, Vec3


class PointLight(ContractModel):
    type: Literal["point"] = "point"
    position: Vec3
    intensity: RGB = Field(description="radiant intensity, W/sr")


class EnvironmentLight(ContractModel):
    type: Literal["environment"] = "environment"
    radiance: RGB = Field(description="constant radiance arriving from every direction")


Light = Annotated[PointLight | EnvironmentLight, Field(discriminator="type")]
