"""Integrator settings.

``path`` is unidirectional path tracing with BSDF importance sampling,
next-event estimation to area and point lights combined by multiple
importance sampling (power heuristic), and Russian roulette.

``max_depth`` counts path segments as Mitsuba does: the camera ray is
segment 1, so 1 shows emitters only and 2 is direct lighting.
Russian roulette starts once a path has ``rr_depth`` segments.

``path`` with ``noise_threshold`` samples adaptively: every 8x8 block of
pixels (the squares of the film's pixel grid, cut by tile edges) takes
samples in rounds until the estimated relative error of its pixels is below
the threshold, at least ``min_spp`` and at most ``spp`` samples per pixel
(docs/adaptive-sampling.md; the frame EXR gets an ``spp`` channel).

``volume`` composites the scene's ``volume`` block front to back (see
`volume`); each of its ``spp`` samples jitters the film position and the
offset of the first step, and ``jitter: false`` puts every sample at the
pixel centre with the steps at the segment midpoints.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, ValidationInfo, model_validator

from .limits import limits_of
from .types import ContractModel


class IntegratorBase(ContractModel):
    spp: int = Field(default=16, ge=1, description="samples per pixel (photon mapping: per pass)")
    seed: int = Field(
        default=0, ge=0, le=2**32 - 1, description="keys the random numbers of the job: another seed, another (independent) noise pattern"
    )

    @model_validator(mode="after")
    def _spp_limit(self, info: ValidationInfo) -> IntegratorBase:
        limits = limits_of(info)
        if self.spp > limits.max_spp:
            raise ValueError(f"spp: {self.spp} exceeds the limit max_spp={limits.max_spp}")
        depth = getattr(self, "max_depth", None)
        if depth is not None and depth > limits.max_depth:
            raise ValueError(f"max_depth: {depth} exceeds the limit max_depth={limits.max_depth}")
        return self


class PathIntegrator(IntegratorBase):
    type: Literal["path"] = Field(default="path", description="`path`: unidirectional path tracing")
    sampler: Literal["sobol", "independent"] = Field(
        default="sobol", description="Owen-scrambled Sobol' (low discrepancy) or independent random numbers"
    )
    max_depth: int = Field(default=8, ge=1, description="path segments, camera ray included")
    rr_depth: int = Field(default=5, ge=1, le=2**31 - 1, description="segments before Russian roulette starts")
    noise_threshold: float | None = Field(
        default=None,
        gt=0.0,
        lt=1.0,
        description="adaptive sampling: each 8x8 pixel block stops once the RMS over its pixels of the estimated relative "
        "standard error (between sample rounds; relative to the pixel's luminance, or to 0.01 where darker) is at most "
        "this, e.g. 0.02; spp is then the most samples a pixel takes. null: every pixel takes spp samples",
    )
    min_spp: int = Field(
        default=16, ge=2, description="adaptive sampling: samples every pixel takes before its block may stop (at most spp)"
    )
    hide_emitters: bool = Field(
        default=False,
        description="camera rays see no emitter: they go on through emitting shapes as if these were not there (what "
        "lies behind shows) and see no environment (the background is transparent), while the emitters still light "
        "the scene (Mitsuba 3.9.1's path integrator hide_emitters; path integrator)",
    )

    @model_validator(mode="after")
    def _adaptive_range(self) -> PathIntegrator:
        if self.noise_threshold is not None and self.min_spp > self.spp:
            raise ValueError(f"min_spp: {self.min_spp} exceeds spp={self.spp} (the most samples a pixel takes)")
        return self


class PhotonIntegrator(IntegratorBase):
    """Photon mapping: a photon pass, then a gather pass (see kernels/integrators/photon_*.cl).

    ``photons`` are emitted per pass, in ``photon_tasks`` chunks (farm tasks).
    The gather estimates indirect light from the ``nearest`` photons within the
    maximum radius (``radius``, world units; default 1/100 of the scene's bounding
    diagonal); direct light is next-event estimation. With ``passes`` > 1 the
    render is progressive: pass i+1 uses r_{i+1}^2 = r_i^2 (i + alpha)/(i + 1),
    and the passes average, converging as passes are added.
    """

    type: Literal["photon"] = Field(default="photon", description="`photon`: (progressive) photon mapping")
    photons: int = Field(default=200_000, ge=1, description="photons emitted per pass")
    photon_tasks: int = Field(default=4, ge=1, le=4096, description="chunks each pass's photons are traced in")
    passes: int = Field(default=1, ge=1, le=1024, description="progressive passes (photon map + gather each)")
    alpha: float = Field(default=0.7, gt=0.0, lt=1.0, description="progressive radius reduction: r_{i+1}^2 = r_i^2 (i + alpha) / (i + 1)")
    radius: float | None = Field(
        # (1e-300, allowed by "> 0", made the photon grid's cell 0: ZeroDivisionError in every tile)
        default=None,
        ge=1e-30,
        description="initial maximum gather radius (world units)",
    )
    nearest: int = Field(default=50, ge=1, le=64, description="photons in the density estimate (at most)")
    max_depth: int = Field(default=8, ge=1, description="bounces of photons and of camera paths through specular surfaces")
    rr_depth: int = Field(
        default=3, ge=1, le=2**31 - 1, description="photon path segments (the emitted ray is the first) before Russian roulette"
    )
    direct_lighting: Literal["nee", "photons"] = Field(
        default="nee",
        description="direct light by next-event estimation (photons then carry indirect and caustic light only), "
        "or from the photon map as well",
    )

    def chunks(self) -> list[tuple[int, int]]:
        """(first photon, count) of each photon task of a pass: the same split everywhere."""
        base, extra = divmod(self.photons, self.photon_tasks)
        out, start = [], 0
        for c in range(self.photon_tasks):
            n = base + (1 if c < extra else 0)
            out.append((start, n))
            start += n
        return out

    @model_validator(mode="after")
    def _photon_limit(self, info: ValidationInfo) -> PhotonIntegrator:
        limits = limits_of(info)
        if self.photons * self.passes > limits.max_photons:
            raise ValueError(f"photons: {self.photons} x {self.passes} passes exceeds the limit max_photons={limits.max_photons}")
        if self.photon_tasks > self.photons:
            raise ValueError("photon_tasks: more tasks than photons")
        return self


class BdptIntegrator(IntegratorBase):
    """Bidirectional path tracing (kernels/integrators/bdpt.cl; docs/bdpt.md).

    Every camera sample traces a camera subpath and a light subpath and joins them
    by every (s, t) strategy of at most ``max_depth`` segments, weighted by multiple
    importance sampling (power heuristic). Light tracing (t = 1) lands anywhere on
    the film: each tile carries a light image that the assembly adds once.
    Supported: every material but rough_dielectric; area, point and spot lights;
    the perspective camera (the others are refused, by field).
    """

    type: Literal["bdpt"] = Field(default="bdpt", description="`bdpt`: bidirectional path tracing")
    max_depth: int = Field(default=8, ge=1, le=16, description="path segments, camera ray included (at most 16: fixed-size subpaths)")
    strategy: tuple[int, int] | None = Field(
        default=None,
        description="debug: render the one strategy [s, t] (s light vertices, t camera vertices) without MIS weights",
    )

    @model_validator(mode="after")
    def _strategy_range(self) -> BdptIntegrator:
        if self.strategy is not None:
            s, t = self.strategy
            if s < 0 or t < 1 or (s, t) == (1, 1) or s + t < 2 or s + t - 1 > self.max_depth:
                raise ValueError(
                    f"strategy: [{s}, {t}] is not a strategy: s >= 0, t >= 1, not [1, 1], 1 <= s + t - 1 <= max_depth ({self.max_depth})"
                )
        return self


class VolumeIntegrator(IntegratorBase):
    type: Literal["volume"] = Field(default="volume", description="`volume`: composites the scene's `volume` front to back")
    jitter: bool = Field(default=True, description="jitter film positions and the first step; false: centres, midpoints")


Integrator = Annotated[PathIntegrator | PhotonIntegrator | BdptIntegrator | VolumeIntegrator, Field(discriminator="type")]
