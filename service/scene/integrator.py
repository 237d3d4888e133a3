"""Integrator settings.

``path`` is unidirectional path tracing with BSDF importance sampling,
next-event estimation to area and point lights combined by multiple
importance sampling (power heuristic), and Russian roulette.

``max_depth`` counts path segments as Mitsuba does: the camera ray is
segment 1, so 1 shows emitters only and 2 is direct lighting.
Russian roulette starts once a path has ``rr_depth`` segments.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, ValidationInfo, model_validator

from .limits import limits_of
from .types import ContractModel


class IntegratorBase(ContractModel):
    spp: int = Field(default=16, ge=1, description="samples per pixel")
    seed: int = Field(default=0, ge=0, le=2**32 - 1, description="keys the random numbers of the job")

    @model_validator(mode="after")
    def _spp_limit(self, info: ValidationInfo) -> "IntegratorBase":
        limits = limits_of(info)
        if self.spp > limits.max_spp:
            raise ValueError(f"spp: {self.spp} exceeds the limit max_spp={limits.max_spp}")
        depth = getattr(self, "max_depth", None)
        if depth is not None and depth > limits.max_depth:
            raise ValueError(f"max_depth: {depth} exceeds the limit max_depth={limits.max_depth}")
        return self


class PathIntegrator(IntegratorBase):
    type: Literal["path"] = "path"
    sampler: Literal["sobol", "independent"] = Field(
        default="sobol", description="Owen-scrambled Sobol' (low discrepancy) or independent random numbers"
    )
    max_depth: int = Field(default=8, ge=1, description="path segments, camera ray included")
    rr_depth: int = Field(default=5, ge=1, description="segments before Russian roulette starts")


# One integrator so far; `photon` and `volume` join this union.
Integrator = PathIntegrator
