"""Size limits a farm enforces on every scene before any kernel runs.

The defaults suit a workstation farm; an operator changes them through the
settings (`CLFARM_LIMIT_*` environment variables, see `service.settings`).
Validation receives them in the pydantic validation context, so the
contract itself imports nothing else of ours.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo


class Limits(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    max_width: int = Field(default=16384, ge=1, description="film.width, pixels")
    max_height: int = Field(default=16384, ge=1, description="film.height, pixels")
    max_pixels: int = Field(default=64 * 1024 * 1024, ge=1, description="film.width × film.height")
    max_spp: int = Field(default=65536, ge=1, description="integrator.spp, samples per pixel")
    max_depth: int = Field(default=1024, ge=1, description="integrator.max_depth, path segments or bounces")
    max_triangles: int = Field(
        default=20_000_000,
        ge=1,
        description="all shapes' triangles together: inline and loaded meshes, 2 per rectangle or quad, 12 per box",
    )
    max_spheres: int = Field(default=1_000_000, ge=0, description="spheres among the shapes")
    max_shapes: int = Field(default=100_000, ge=1, description="entries of shapes")
    max_materials: int = Field(default=100_000, ge=1, description="entries of materials")
    max_lights: int = Field(default=10_000, ge=0, description="entries of lights (area lights, being shapes, do not count)")
    max_inline_vertices: int = Field(default=2_000_000, ge=3, description="vertices of one inline mesh")
    max_volume_voxels: int = Field(default=512**3, ge=1, description="voxels of the volume's grid (nx × ny × nz)")
    max_texture_texels: int = Field(
        default=64 * 1024 * 1024,
        ge=1,
        description="all image textures' texels together (each is 16 bytes on the device, plus a third for its mip levels)",
    )
    max_photons: int = Field(default=100_000_000, ge=1, description="photons × passes of a photon-mapping job")
    max_frames: int = Field(default=10_000, ge=1, description="frames of an animation's range (start to end by step)")
    max_animation_keys: int = Field(default=100_000, ge=1, description="keyframes of all an animation's tracks together")
    max_tasks: int = Field(
        default=4_000_000,
        ge=1,
        description="tiles × frames of one job (with photon mapping, (tiles + passes × photon_tasks) × frames): its farm "
        "tasks (a 4K shot of 240 frames in 32-px tiles is 1.94M). "
        "The bound is Redis memory: ~400 bytes a task queued, ~730 done, kept until the job is deleted "
        "(4M: ~2.8 GiB); the tasks are enqueued in chunks (settings.enqueue_chunk), so their number does "
        "not block the farm, but a cancel or delete is still one Redis script over every task (~60 µs each)",
    )
    max_json_depth: int = Field(default=64, ge=8, description="levels of nested arrays and objects in a scene document")
    max_coordinate: int = Field(
        default=1_000_000,
        ge=1,
        description="largest |component| of a scene point, direction, scale or radius and of a mesh vertex (world units)",
    )


DEFAULT_LIMITS = Limits()


def limits_of(info: ValidationInfo | None) -> Limits:
    """The limits passed as ``context={"limits": Limits(...)}``, else the defaults."""
    ctx = info.context if info is not None else None
    if isinstance(ctx, dict) and isinstance(ctx.get("limits"), Limits):
        return ctx["limits"]
    return DEFAULT_LIMITS
