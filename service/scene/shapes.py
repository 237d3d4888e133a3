"""Shapes: triangle meshes, analytic spheres, rectangles, quads and boxes.

Every shape has a ``material`` (the name of an entry of ``Scene.materials``, or
an inline material), an optional ``transform`` (see `transforms`), and an
optional ``emission`` radiance (linear RGB, W·sr⁻¹·m⁻²) that turns it into an
area light. Emission leaves the front side only (along the shape normal)
unless ``emission_two_sided`` is set. ``flip_normals`` turns the front side
around.

* ``mesh``       inline ``vertices`` + ``indices`` (+ optional per-vertex ``normals``), or a
                 Wavefront OBJ / PLY ``file`` (a path relative to the scene file), or a
                 farm ``asset`` (its sha256, with ``format``). Triangles wind
                 counter-clockwise about their normal.
* ``sphere``     ``center``, ``radius``; a transform may move, rotate and scale it uniformly.
* ``rectangle``  the square [−1, 1]² in the z = 0 plane, normal +z, placed by ``transform``.
* ``quad``       four explicit corners p0 p1 p2 p3 (counter-clockwise about the normal).
* ``box``        the axis-aligned box [min, max] (default [−1, 1]³), outward normals, then
                 ``transform``.
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Discriminator, Field, Tag, ValidationInfo, model_validator

from .limits import limits_of
from .materials import Material
from .transforms import Transform, compose
from .types import RGB, ContractModel, Sha256, Vec3, external_format


class ShapeBase(ContractModel):
    material: Annotated[
        Annotated[str, Tag("name")] | Annotated[Material, Tag("inline")],
        Discriminator(lambda v: "name" if isinstance(v, str) else "inline"),
    ] = Field(default="default", description="material name or inline material")
    emission: RGB | None = Field(
        default=None,
        description="emitted radiance in W·sr⁻¹·m⁻², linear RGB, the same at every point and direction of the front side; "
        "makes the shape an area light",
    )
    emission_two_sided: bool = Field(default=False, description="emit from both sides; false: from the front side only")
    flip_normals: bool = Field(default=False, description="turn the front side (the normal, and the side that emits) around")
    transform: Transform | None = Field(default=None, description="object-to-world steps, applied in the order written")
    name: str | None = Field(default=None, max_length=200, description="a label for people; the renderer ignores it")

    def matrix(self) -> np.ndarray:
        return compose(self.transform)

    def is_emitter(self) -> bool:
        return self.emission is not None and max(self.emission) > 0.0


class Mesh(ShapeBase):
    type: Literal["mesh"] = Field(default="mesh", description="`mesh`: triangles, inline or from an OBJ or PLY file")
    vertices: list[Vec3] | None = Field(default=None, description="inline vertex positions, object space (world units)")
    indices: list[tuple[int, int, int]] | None = Field(
        default=None, description="inline triangles: 0-based indices into `vertices`, counter-clockwise about the front normal"
    )
    normals: list[Vec3] | None = Field(default=None, description="per-vertex normals (smooth shading)")
    uvs: list[tuple[float, float]] | None = Field(default=None, description="per-vertex texture coordinates (u, v)")
    file: str | None = Field(default=None, max_length=4096, description="OBJ or PLY path, relative to the scene file")
    asset: Sha256 | None = Field(default=None, description="sha256 of an uploaded OBJ or PLY asset")
    format: Literal["obj", "ply"] | None = Field(default=None, description="file format of `file` or `asset`")

    @model_validator(mode="after")
    def _check(self, info: ValidationInfo) -> Mesh:
        sources = [self.vertices is not None, self.file is not None, self.asset is not None]
        if sum(sources) != 1:
            raise ValueError("give exactly one of vertices+indices, file or asset")
        self.format = external_format(self.file, self.asset, self.format, ("obj", "ply"))  # type: ignore[assignment]
        if self.vertices is not None:
            limits = limits_of(info)
            if self.indices is None or len(self.indices) == 0:
                raise ValueError("indices: a mesh needs at least one triangle")
            if len(self.vertices) < 3:
                raise ValueError("vertices: a mesh needs at least 3 vertices")
            if len(self.vertices) > limits.max_inline_vertices:
                raise ValueError(f"vertices: {len(self.vertices)} exceeds the limit max_inline_vertices={limits.max_inline_vertices}")
            idx = np.asarray(self.indices, dtype=np.int64)
            bad = np.nonzero((idx < 0) | (idx >= len(self.vertices)))
            if bad[0].size:
                t, c = int(bad[0][0]), int(bad[1][0])
                raise ValueError(f"indices[{t}][{c}]: {int(idx[t, c])} is out of range (the mesh has {len(self.vertices)} vertices)")
            if self.normals is not None and len(self.normals) != len(self.vertices):
                raise ValueError("normals: must have one entry per vertex")
            if self.uvs is not None:
                if len(self.uvs) != len(self.vertices):
                    raise ValueError("uvs: must have one entry per vertex")
                if not np.all(np.isfinite(np.asarray(self.uvs, np.float64))):
                    raise ValueError("uvs: must be finite numbers")
        elif self.indices is not None or self.normals is not None or self.uvs is not None:
            raise ValueError("indices, normals and uvs go with inline vertices only")
        return self

    def triangle_count(self) -> int | None:
        return len(self.indices) if self.indices is not None else None


class Sphere(ShapeBase):
    type: Literal["sphere"] = Field(default="sphere", description="`sphere`: an analytic sphere")
    center: Vec3 = Field(default=(0.0, 0.0, 0.0), description="centre in object space (world units), before `transform`")
    radius: float = Field(default=1.0, gt=0.0, description="radius in object space (world units); `transform` may scale it uniformly")

    @model_validator(mode="after")
    def _uniform_scale(self, info: ValidationInfo) -> Sphere:
        bound = limits_of(info).max_coordinate
        if self.radius > bound:
            raise ValueError(f"radius: {self.radius:g} is beyond the limit max_coordinate={bound} (world units)")
        m = self.matrix()[:3, :3]
        s = np.linalg.svd(m, compute_uv=False)
        if s.max() - s.min() > 1e-6 * s.max():
            raise ValueError("transform: a sphere accepts only uniform scale (use a mesh for an ellipsoid)")
        return self

    def world_center_radius(self) -> tuple[np.ndarray, float]:
        m = self.matrix()
        c = m[:3, :3] @ np.asarray(self.center) + m[:3, 3]
        scale = float(np.linalg.svd(m[:3, :3], compute_uv=False).max())
        return c, self.radius * scale


class Rectangle(ShapeBase):
    type: Literal["rectangle"] = Field(
        default="rectangle", description="`rectangle`: the square [-1, 1]² in the z = 0 plane, normal +z, placed by `transform`"
    )


class Quad(ShapeBase):
    type: Literal["quad"] = Field(default="quad", description="`quad`: a planar quadrilateral of four corners")
    vertices: tuple[Vec3, Vec3, Vec3, Vec3] = Field(description="p0 p1 p2 p3, counter-clockwise about the normal")

    @model_validator(mode="after")
    def _non_degenerate(self) -> Quad:
        p = np.asarray(self.vertices, dtype=np.float64)
        n = np.cross(p[1] - p[0], p[2] - p[0]) + np.cross(p[2] - p[0], p[3] - p[0])
        if np.linalg.norm(n) < 1e-12:
            raise ValueError("vertices: the quad has zero area")
        return self


class Box(ShapeBase):
    type: Literal["box"] = Field(default="box", description="`box`: an axis-aligned box with outward normals, then `transform`")
    min: Vec3 = Field(default=(-1.0, -1.0, -1.0), description="the corner with the smallest coordinates, object space (world units)")
    max: Vec3 = Field(default=(1.0, 1.0, 1.0), description="the corner with the largest coordinates, object space (world units)")

    @model_validator(mode="after")
    def _ordered(self) -> Box:
        for i, axis in enumerate("xyz"):
            if self.max[i] <= self.min[i]:
                raise ValueError(f"max: {axis} must be greater than min {axis}")
        return self


Shape = Annotated[Mesh | Sphere | Rectangle | Quad | Box, Field(discriminator="type")]
