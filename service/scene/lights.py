"""Lights that are not shapes. (A shape with ``emission`` is an area light.)

* ``point``        an isotropic point source of ``intensity`` (W/sr, linear RGB) at
                   ``position``: irradiance I·cos θ / d² at distance d.
* ``environment``  a constant background radiance seen by every ray that leaves the
                   scene (at most one per scene).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from .types import ContractModel, Emission, Vec3


class PointLight(ContractModel):
    type: Literal["point"] = Field(default="point", description="`point`: an isotropic point source")
    position: Vec3 = Field(description="position in world space (world units)")
    intensity: Emission = Field(description="radiant intensity in W·sr⁻¹, linear RGB: irradiance I·cos θ / d² at distance d")


class EnvironmentLight(ContractModel):
    type: Literal["environment"] = Field(default="environment", description="`environment`: light from every direction")
    radiance: Emission = Field(
        description="constant radiance in W·sr⁻¹·m⁻², linear RGB, arriving from every direction (seen by every ray that leaves the scene)"
    )


Light = Annotated[PointLight | EnvironmentLight, Field(discriminator="type")]
