"""Surface materials (BSDFs). Emission is not a material: it belongs to a shape.

* ``diffuse``      Lambertian, f = ρ/π; importance-sampled by a cosine-weighted hemisphere.
* ``blinn_phong``  f = kd/π + ks·(n+8)/(8π)·(N·H)^n (energy-normalised Blinn-Phong of the
                   notes); samples the half vector from (n+1)/(2π)·cos^n θ_h, or the diffuse
                   lobe, chosen by the lobes' weights. kd + ks must not exceed 1 per channel.
* ``mirror``       ideal specular reflection scaled by ``reflectance``.
* ``conductor``    ideal specular reflection with the Fresnel reflectance of a metal of
                   complex index ``eta + i·k`` (per RGB channel), times ``tint``.
* ``dielectric``   smooth glass: Snell refraction n_i sin θ_i = n_t sin θ_t with Fresnel
                   reflectance; reflection or refraction chosen with probability F.

``reflectance`` (diffuse) and ``kd`` (blinn_phong) may be a texture instead of an
RGB triple (`service.scene.textures`); a Blinn-Phong ``kd`` texture is clamped to
1 − ks per channel, so that the energy bound holds.

``two_sided`` (diffuse, blinn_phong): shade the back face as if it were the front
(the default, as most users expect); false makes the back face black, as
Mitsuba's one-sided BSDFs do.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from .textures import Reflectance, Texture
from .types import RGB, Albedo, ContractModel


class Diffuse(ContractModel):
    type: Literal["diffuse"] = Field(default="diffuse", description="`diffuse`: Lambertian, f = ρ/π")
    reflectance: Reflectance = Field(default=(0.5, 0.5, 0.5), description="linear-RGB albedo, or a texture")
    two_sided: bool = Field(default=True, description="shade the back face as the front; false: the back face is black")

    def textures(self) -> dict[str, Texture]:
        return {} if isinstance(self.reflectance, tuple) else {"reflectance": self.reflectance}


class BlinnPhong(ContractModel):
    type: Literal["blinn_phong"] = Field(default="blinn_phong", description="`blinn_phong`: energy-normalised Blinn-Phong")
    kd: Reflectance = Field(default=(0.5, 0.5, 0.5), description="diffuse reflectance, or a texture")
    ks: Albedo = Field(default=(0.04, 0.04, 0.04), description="specular reflectance, linear RGB; kd + ks <= 1 per channel")
    exponent: float = Field(default=64.0, ge=1.0, le=100000.0, description="Blinn-Phong shininess")
    two_sided: bool = Field(default=True, description="shade the back face as the front; false: the back face is black")

    @model_validator(mode="after")
    def _energy(self) -> BlinnPhong:
        if not isinstance(self.kd, tuple):
            return self  # a texture is clamped to 1 - ks
        for i in range(3):
            if self.kd[i] + self.ks[i] > 1.0 + 1e-6:
                raise ValueError(f"ks: kd + ks must be <= 1 in every channel (channel {i} is {self.kd[i] + self.ks[i]:.3g})")
        return self

    def textures(self) -> dict[str, Texture]:
        return {} if isinstance(self.kd, tuple) else {"kd": self.kd}


class Mirror(ContractModel):
    type: Literal["mirror"] = Field(default="mirror", description="`mirror`: ideal specular reflection")
    reflectance: Albedo = Field(default=(1.0, 1.0, 1.0), description="linear-RGB factor on the reflected light")


class Conductor(ContractModel):
    type: Literal["conductor"] = Field(default="conductor", description="`conductor`: a smooth metal (Fresnel reflectance)")
    # Default: gold at the RGB primaries' wavelengths (the values Mitsuba's "Au" reduces to).
    eta: RGB = Field(default=(0.143119, 0.374957, 1.44248), description="real part of the complex index of refraction, per RGB channel")
    k: RGB = Field(default=(3.98316, 2.38572, 1.60322), description="imaginary part (absorption) of the complex index, per RGB channel")
    tint: Albedo = Field(default=(1.0, 1.0, 1.0), description="linear-RGB factor on the Fresnel reflectance")

    @model_validator(mode="after")
    def _positive_eta(self) -> Conductor:
        if min(self.eta) <= 0.0:
            raise ValueError("eta: must be > 0 in every channel")
        return self


class Dielectric(ContractModel):
    type: Literal["dielectric"] = Field(
        default="dielectric", description="`dielectric`: smooth glass (Fresnel reflection and Snell refraction)"
    )
    ior: float = Field(default=1.5, gt=1.0, le=10.0, description="interior index of refraction (exterior is 1)")
    tint: Albedo = Field(default=(1.0, 1.0, 1.0), description="scales reflection and transmission")


Material = Annotated[Diffuse | BlinnPhong | Mirror | Conductor | Dielectric, Field(discriminator="type")]
