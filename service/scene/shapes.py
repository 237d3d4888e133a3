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
* ``sphere``     ``center``, ``radius``; a transform may move, rotate and scale it (a non-uniform scale makes
                 it an ellipsoid, intersected analytically in object space; an ellipsoid cannot emit yet).
* ``rectangle``  the square [−1, 1]² in the z = 0 plane, normal +z, placed by ``transform``.
* ``disk``       the unit disk in the z = 0 plane, normal +z (``radius``, ``center``), placed by ``transform``:
                 exact (a record of the BVH's sphere tree, not triangles), with Mitsuba's polar (u, v).
* ``quad``       four explicit corners p0 p1 p2 p3 (counter-clockwise about the normal).
* ``box``        the axis-aligned box [min, max] (default [−1, 1]³), outward normals, then
                 ``transform``.

Smooth shapes, cut into triangles by the worker (`worker.tessellation`; docs/surfaces.md):

* ``bezier_patches``   bicubic Bézier patches of 16 control points each, inline or as the
                       classic teapot format (a vertex list and 16 indices per patch).
* ``bspline_surface``  a B-spline surface on open uniform knots: a control grid and degrees.
* ``curve``            a Bézier chain or a B-spline swept into a ``tube`` or a ``ribbon``.
* ``terrain``          a heightfield over scattered (x, y, h) points, triangulated by Delaunay.

A mesh takes ``quads`` beside ``indices``, and ``subdivide: N`` (Catmull-Clark, N levels,
optional sharp ``creases``). The first three take ``tolerance``, the largest distance (world
units) between the surface and its triangles, and optionally ``pixel_tolerance``, a
tolerance in pixels of the film at the shape's nearest distance from the camera (the finer
of the two is kept); the segment counts follow in closed form
(`tessellation_bounds`), capped by ``max_segments``. The triangles every shape will
become are counted from these inputs before any is made, against ``max_triangles``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Annotated, Literal, NamedTuple

import numpy as np
from pydantic import Discriminator, Field, Tag, ValidationInfo, model_validator

from . import tessellation_bounds as tb
from .limits import limits_of
from .materials import Material
from .textures import Texture
from .transforms import Transform, compose, transform_points
from .types import ContractModel, Emission, Sha256, Vec3, external_format

UnitFloat = Annotated[float, Field(ge=0.0, le=1.0)]


class ShapeBase(ContractModel):
    material: Annotated[
        Annotated[str, Tag("name")] | Annotated[Material, Tag("inline")],
        Discriminator(lambda v: "name" if isinstance(v, str) else "inline"),
    ] = Field(default="default", description="material name or inline material")
    emission: Emission | None = Field(
        default=None,
        description="emitted radiance in W·sr⁻¹·m⁻², linear RGB, the same at every point and direction of the front side; "
        "makes the shape an area light",
    )
    emission_texture: Texture | None = Field(
        default=None,
        description="multiplies `emission` per point at the surface's (u, v) (glTF's emissiveTexture; a colour texture: "
        "8-bit images are sRGB); the path tracer only",
    )
    emission_two_sided: bool = Field(default=False, description="emit from both sides; false: from the front side only")
    flip_normals: bool = Field(default=False, description="turn the front side (the normal, and the side that emits) around")
    transform: Transform | None = Field(default=None, description="object-to-world steps, applied in the order written")
    name: str | None = Field(default=None, max_length=200, description="a label for people; the renderer ignores it")

    def matrix(self) -> np.ndarray:
        return compose(self.transform)

    def is_emitter(self) -> bool:
        return self.emission is not None and max(self.emission) > 0.0

    @model_validator(mode="after")
    def _emission_texture(self):
        if self.emission_texture is not None and self.emission is None:
            raise ValueError("emission_texture: multiplies emission, which is not given")
        return self


def first_out_of_range(faces: Sequence[Sequence[int]], n: int) -> tuple[int, int] | None:
    """(face, corner) of the first index outside [0, n), or None. JSON allows any integer: one past
    int64 (2**64) is out of range too, clipped before numpy sees it (np.asarray raised OverflowError: a 500)."""
    try:
        idx = np.asarray(faces, dtype=np.int64)
    except OverflowError:
        idx = np.asarray([[min(max(v, -1), n) for v in face] for face in faces], dtype=np.int64)
    bad = np.nonzero((idx < 0) | (idx >= n))
    return (int(bad[0][0]), int(bad[1][0])) if bad[0].size else None


class Mesh(ShapeBase):
    type: Literal["mesh"] = Field(default="mesh", description="`mesh`: triangles, inline or from an OBJ or PLY file")
    vertices: list[Vec3] | None = Field(default=None, description="inline vertex positions, object space (world units)")
    indices: list[tuple[int, int, int]] | None = Field(
        default=None, description="inline triangles: 0-based indices into `vertices`, counter-clockwise about the front normal"
    )
    normals: list[Vec3] | None = Field(default=None, description="per-vertex normals (smooth shading)")
    uvs: list[tuple[float, float]] | None = Field(default=None, description="per-vertex texture coordinates (u, v)")
    tangents: list[tuple[float, float, float, float]] | None = Field(
        default=None,
        description="per-vertex tangents (x, y, z, w) for normal maps, object space: xyz along +u, the bitangent "
        "w cross(normal, tangent) along +v (glTF's TANGENT); none: computed at load (MikkTSpace convention)",
    )
    colors: list[tuple[UnitFloat, UnitFloat, UnitFloat]] | None = Field(
        default=None,
        description="per-vertex linear-RGB colours in [0, 1] (glTF's COLOR_0), interpolated over each triangle: they multiply "
        "the material's base colour (diffuse `reflectance`, blinn_phong `kd`, gltf_pbr `base_color`, textures included)",
    )
    vertex_colors: bool = Field(
        default=False,
        description="with a PLY `file` or `asset`: take its vertices' red, green, blue as `colors` (integer types such as "
        "uchar are read as sRGB-encoded display colours and decoded to linear; float types are linear); false: the file's "
        "colours are ignored",
    )
    file: str | None = Field(default=None, max_length=4096, description="OBJ or PLY path, relative to the scene file")
    asset: Sha256 | None = Field(default=None, description="sha256 of an uploaded OBJ or PLY asset")
    format: Literal["obj", "ply"] | None = Field(default=None, description="file format of `file` or `asset`")
    quads: list[tuple[int, int, int, int]] | None = Field(
        default=None,
        description="inline quadrilaterals beside (or instead of) `indices`: 0-based indices into `vertices`, counter-clockwise; "
        "each becomes two triangles, or four quads per `subdivide` level",
    )
    subdivide: int = Field(
        default=0,
        ge=0,
        le=64,
        description="Catmull-Clark levels (inline meshes): each face of k corners becomes k quads, then each quad 4; "
        "the triangle count is checked before any is made",
    )
    creases: list[tuple[int, int]] | None = Field(
        default=None, description="edges (pairs of vertex indices) kept sharp by `subdivide`, like the boundary"
    )

    @model_validator(mode="after")
    def _check(self, info: ValidationInfo) -> Mesh:
        sources = [self.vertices is not None, self.file is not None, self.asset is not None]
        if sum(sources) != 1:
            raise ValueError("give exactly one of vertices+indices, file or asset")
        self.format = external_format(self.file, self.asset, self.format, ("obj", "ply"))  # type: ignore[assignment]
        if self.vertex_colors and (self.vertices is not None or self.format != "ply"):
            raise ValueError("vertex_colors: reads a PLY file's colours (give a .ply file or asset; inline meshes give colors)")
        if self.vertices is None and (self.subdivide or self.quads is not None or self.creases is not None):
            raise ValueError("subdivide: quads, creases and subdivide go with inline vertices only")
        if self.vertices is not None:
            limits = limits_of(info)
            if not self.indices and not self.quads:
                raise ValueError("indices: a mesh needs at least one triangle (or quad)")
            if len(self.vertices) < 3:
                raise ValueError("vertices: a mesh needs at least 3 vertices")
            if len(self.vertices) > limits.max_inline_vertices:
                raise ValueError(f"vertices: {len(self.vertices)} exceeds the limit max_inline_vertices={limits.max_inline_vertices}")
            n = len(self.vertices)
            for name, faces in (("indices", self.indices), ("quads", self.quads), ("creases", self.creases)):
                if not faces:
                    continue
                bad = first_out_of_range(faces, n)
                if bad is not None:
                    t, c = bad
                    raise ValueError(f"{name}[{t}][{c}]: {faces[t][c]} is out of range (the mesh has {n} vertices)")
            if self.subdivide:
                self._check_subdivision(limits.max_triangles)
            if self.normals is not None and len(self.normals) != len(self.vertices):
                raise ValueError("normals: must have one entry per vertex")
            if self.uvs is not None:
                if len(self.uvs) != len(self.vertices):
                    raise ValueError("uvs: must have one entry per vertex")
                with np.errstate(over="ignore"):  # finite in float32, as the device holds them (1e300 was inf there)
                    if not np.all(np.isfinite(np.asarray(self.uvs, np.float64).astype(np.float32))):
                        raise ValueError("uvs: must be finite numbers (within float32's range, |uv| < 3.4e38)")
            if self.colors is not None:
                if len(self.colors) != len(self.vertices):
                    raise ValueError("colors: must have one entry per vertex")
                if self.quads is not None or self.subdivide:
                    raise ValueError("colors: with triangles (indices) only, not with quads or subdivide")
            if self.tangents is not None:
                tangents = np.asarray(self.tangents, np.float64)
                if len(tangents) != len(self.vertices):
                    raise ValueError("tangents: must have one entry per vertex")
                with np.errstate(over="ignore"):
                    if not np.all(np.isfinite(tangents.astype(np.float32))):
                        raise ValueError("tangents: must be finite numbers (within float32's range)")
                if self.subdivide:
                    raise ValueError("tangents: not with subdivide (the subdivided surface's tangents are computed)")
        elif any(x is not None for x in (self.indices, self.normals, self.uvs, self.tangents, self.colors)):
            raise ValueError("indices, normals, uvs, tangents and colors go with inline vertices only")
        return self

    def _check_subdivision(self, max_triangles: int) -> None:
        """Before any geometry: the count, then a manifold (each edge in at most two faces, consistently wound)."""
        n = self.triangle_count() or 0
        if n > max_triangles:
            raise ValueError(f"subdivide: {self.subdivide} levels make {n} triangles, beyond the limit max_triangles={max_triangles}")
        if self.normals is not None:
            raise ValueError("normals: a subdivided mesh takes its normals from the subdivided surface; leave them out")
        rings = [np.asarray(f, np.int64) for f in (self.indices, self.quads) if f]
        frm = np.concatenate([r.ravel() for r in rings])
        to = np.concatenate([np.roll(r, -1, axis=1).ravel() for r in rings])
        directed = np.stack([frm, to], 1)
        if np.any(frm == to):
            raise ValueError("indices: a face repeats a vertex; Catmull-Clark needs distinct corners")
        if len(np.unique(directed, axis=0)) != len(directed):
            raise ValueError("indices: two faces run along an edge in the same direction (a non-manifold or inconsistently wound mesh)")
        edges = np.unique(np.sort(directed, axis=1), axis=0)
        if self.creases:
            c = np.sort(np.asarray(self.creases, np.int64), axis=1)
            known = np.isin(c[:, 0] * len(self.vertices or ()) + c[:, 1], edges[:, 0] * len(self.vertices or ()) + edges[:, 1])
            if not known.all():
                i = int(np.nonzero(~known)[0][0])
                raise ValueError(f"creases[{i}]: ({self.creases[i][0]}, {self.creases[i][1]}) is not an edge of the mesh")

    def triangle_count(self) -> int | None:
        """Triangles of an inline mesh (None for a file or asset): T + 2Q, or 2·(3T + 4Q)·4^(N−1) after N levels."""
        if self.vertices is None:
            return None
        t, q = len(self.indices or ()), len(self.quads or ())
        if self.subdivide == 0:
            return t + 2 * q
        return 2 * (3 * t + 4 * q) * 4 ** (self.subdivide - 1)


class Sphere(ShapeBase):
    type: Literal["sphere"] = Field(default="sphere", description="`sphere`: an analytic sphere")
    center: Vec3 = Field(default=(0.0, 0.0, 0.0), description="centre in object space (world units), before `transform`")
    radius: float = Field(
        default=1.0,
        gt=0.0,
        description="radius in object space (world units); a `transform` that scales unevenly makes it an ellipsoid",
    )

    @model_validator(mode="after")
    def _ellipsoid(self, info: ValidationInfo) -> Sphere:
        bound = limits_of(info).max_coordinate
        if self.radius > bound:
            raise ValueError(f"radius: {self.radius:g} is beyond the limit max_coordinate={bound} (world units)")
        s = np.linalg.svd(self.matrix()[:3, :3], compute_uv=False)
        if s.min() <= 1e-9 * s.max():
            raise ValueError("transform: flattens the sphere (a scale of 0 along some axis)")
        if self.is_ellipsoid() and self.emission is not None and max(self.emission) > 0.0:
            raise ValueError("emission: an ellipsoid (a sphere with a non-uniform scale) cannot emit yet; use a mesh")
        return self

    def is_ellipsoid(self) -> bool:
        """Whether the transform scales unevenly (singular values differ by more than 1e-6, relatively)."""
        s = np.linalg.svd(self.matrix()[:3, :3], compute_uv=False)
        return bool(s.max() - s.min() > 1e-6 * s.max())

    def ellipsoid_map(self) -> tuple[np.ndarray, np.ndarray]:
        """(c, A): the world surface is c + A u over unit vectors u (A: the transform's 3x3 part
        times the radius), float64."""
        m = self.matrix()
        return m[:3, :3] @ np.asarray(self.center) + m[:3, 3], m[:3, :3] * self.radius

    def world_center_radius(self) -> tuple[np.ndarray, float]:
        """Centre and radius; for an ellipsoid the largest semi-axis (a bounding sphere)."""
        m = self.matrix()
        c = m[:3, :3] @ np.asarray(self.center) + m[:3, 3]
        scale = float(np.linalg.svd(m[:3, :3], compute_uv=False).max())
        return c, self.radius * scale


class Rectangle(ShapeBase):
    type: Literal["rectangle"] = Field(
        default="rectangle", description="`rectangle`: the square [-1, 1]² in the z = 0 plane, normal +z, placed by `transform`"
    )


class Disk(ShapeBase):
    type: Literal["disk"] = Field(
        default="disk",
        description="`disk`: a flat disk, exact (not tessellated): the unit disk in the z = 0 plane, normal +z, scaled by "
        "`radius`, moved to `center`, then placed by `transform` (Mitsuba's disk is the unit disk under to_world; a non-uniform "
        "scale or a shear makes it an ellipse). (u, v) = (r, φ/2π) as Mitsuba's: r the distance from the centre in units of the "
        "radius, φ = atan2(y, x) in [0, 2π) in the disk's own plane",
    )
    center: Vec3 = Field(default=(0.0, 0.0, 0.0), description="centre in object space (world units), before `transform`")
    radius: float = Field(default=1.0, gt=0.0, description="radius in object space (world units), before `transform`")

    @model_validator(mode="after")
    def _check(self, info: ValidationInfo) -> Disk:
        bound = limits_of(info).max_coordinate
        if self.radius > bound:
            raise ValueError(f"radius: {self.radius:g} is beyond the limit max_coordinate={bound} (world units)")
        _, a, b = self.world_axes()
        if np.linalg.norm(np.cross(a, b)) <= 1e-12 * max(float(np.dot(a, a) + np.dot(b, b)), 1e-300):
            raise ValueError("transform: flattens the disk into a line (its two axes are parallel or zero)")
        return self

    def world_axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(c, a, b), float64: the world disk is c + x a + y b over x² + y² ≤ 1 (a, b: the images of the object x and
        y axes times the radius)."""
        m = self.matrix()
        c = m[:3, :3] @ np.asarray(self.center, np.float64) + m[:3, 3]
        return c, m[:3, 0] * self.radius, m[:3, 1] * self.radius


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


class View(NamedTuple):
    """What a pixel tolerance needs of the scene: the camera's eye, and the world span of one pixel at
    distance d, ``per_distance·d + constant`` (`Camera.pixel_span`: a pinhole's grows with d, an
    orthographic camera's is constant)."""

    eye: tuple[float, float, float]
    per_distance: float
    constant: float


class SmoothShape(ShapeBase):
    """A shape cut into triangles to a tolerance (`tessellation_bounds`)."""

    tolerance: float = Field(
        default=0.01,
        ge=1e-6,
        le=1e6,
        description="the largest distance between the surface and its triangles, world units (the closed-form bound of "
        "tessellation_bounds; `max_segments` caps it)",
    )
    pixel_tolerance: float | None = Field(
        default=None,
        gt=0.0,
        le=1000.0,
        description="a tolerance in film pixels, turned into world units at the shape's nearest distance from the camera; "
        "the finer of this and `tolerance` is kept",
    )
    max_segments: int = Field(
        default=64, ge=1, le=1024, description="most segments along each parameter of a patch, surface or curve piece"
    )

    def world_points(self) -> np.ndarray:
        raise NotImplementedError

    def object_tolerance(self, view: View | None, groups: np.ndarray | None = None):
        """The object-space tolerance (one per group of points, e.g. per patch, when ``groups`` (k, ..., 3) is given)."""
        m = self.matrix()
        tol = tb.world_tolerance(self.tolerance, m)
        if self.pixel_tolerance is None or view is None:
            return tol
        pts = groups if groups is not None else self.world_points()[None]
        world = transform_points(m, np.asarray(pts, np.float64).reshape(-1, 3)).reshape(len(pts), -1, 3)
        px = tb.pixel_tolerance(self.pixel_tolerance, world, view.eye, view.per_distance, view.constant)
        px = np.minimum(tol, np.atleast_1d(px) * (tol / self.tolerance))  # the same stretch as the world tolerance
        return px if groups is not None else float(px[0])


Patch = Annotated[list[Vec3], Field(min_length=16, max_length=16)]


class BezierPatches(SmoothShape):
    type: Literal["bezier_patches"] = Field(default="bezier_patches", description="`bezier_patches`: bicubic Bézier patches")
    patches: list[Patch] | None = Field(
        default=None,
        description="patches of 16 control points each, row by row: point 4i + j is P_ij, i along u and j along v (object space)",
    )
    vertices: list[Vec3] | None = Field(default=None, description="the teapot format: control points that `patch_indices` name")
    patch_indices: list[Annotated[list[int], Field(min_length=16, max_length=16)]] | None = Field(
        default=None, description="the teapot format: 16 0-based indices into `vertices` per patch, row by row as in `patches`"
    )

    @model_validator(mode="after")
    def _check(self, info: ValidationInfo) -> BezierPatches:
        limit = limits_of(info).max_inline_vertices
        if (self.patches is None) == (self.vertices is None) or (self.patches is not None and self.patch_indices is not None):
            raise ValueError("give exactly one of patches, or vertices + patch_indices")
        if self.patches is not None:
            if not self.patches:
                raise ValueError("patches: give at least one patch")
            if 16 * len(self.patches) > limit:
                raise ValueError(f"patches: {16 * len(self.patches)} control points exceed the limit max_inline_vertices={limit}")
        else:
            if not self.patch_indices:
                raise ValueError("patch_indices: give at least one patch")
            if len(self.vertices or ()) > limit or 16 * len(self.patch_indices) > limit:
                raise ValueError(f"vertices: the control points exceed the limit max_inline_vertices={limit}")
            bad = first_out_of_range(self.patch_indices, len(self.vertices or ()))
            if bad is not None:
                t, c = bad
                n = len(self.vertices or ())
                raise ValueError(f"patch_indices[{t}][{c}]: {self.patch_indices[t][c]} is out of range ({n} vertices)")
        return self

    def nets(self) -> np.ndarray:
        """(k, 4, 4, 3) control nets, object space."""
        if self.patches is not None:
            return np.asarray(self.patches, np.float64).reshape(-1, 4, 4, 3)
        return np.asarray(self.vertices, np.float64)[np.asarray(self.patch_indices, np.int64)].reshape(-1, 4, 4, 3)

    def world_points(self) -> np.ndarray:
        return self.nets().reshape(-1, 3)

    def segments(self, view: View | None = None) -> np.ndarray:
        """(k, 2) segments (nu, nv) of each patch."""
        nets = self.nets()
        return tb.bezier_patch_segments(nets, self.object_tolerance(view, nets), self.max_segments)

    def triangle_count(self, view: View | None = None) -> int:
        seg = self.segments(view)
        return int(2 * (seg[:, 0] * seg[:, 1]).sum())


class BSplineSurface(SmoothShape):
    type: Literal["bspline_surface"] = Field(
        default="bspline_surface", description="`bspline_surface`: a B-spline surface on open uniform knots"
    )
    control_points: list[list[Vec3]] = Field(
        description="the control grid, object space: rows along u, each row the same number of points along v"
    )
    degree: tuple[Annotated[int, Field(ge=1, le=7)], Annotated[int, Field(ge=1, le=7)]] = Field(
        default=(3, 3), description="(p, q): the degrees along u and v; a direction needs at least degree + 1 control points"
    )

    @model_validator(mode="after")
    def _check(self, info: ValidationInfo) -> BSplineSurface:
        rows = self.control_points
        if not rows or any(len(r) != len(rows[0]) for r in rows):
            raise ValueError("control_points: give rows of equal length")
        nu, nv = len(rows), len(rows[0])
        limit = limits_of(info).max_inline_vertices
        if nu * nv > limit:
            raise ValueError(f"control_points: {nu * nv} points exceed the limit max_inline_vertices={limit}")
        for axis, n, p in (("u", nu, self.degree[0]), ("v", nv, self.degree[1])):
            if n < p + 1:
                raise ValueError(f"control_points: degree {p} along {axis} needs at least {p + 1} points (got {n})")
            if n - p > self.max_segments:
                raise ValueError(f"max_segments: {self.max_segments} is fewer than the {n - p} knot spans along {axis}")
        return self

    def grid(self) -> np.ndarray:
        return np.asarray(self.control_points, np.float64)

    def world_points(self) -> np.ndarray:
        return self.grid().reshape(-1, 3)

    def segments(self, view: View | None = None) -> tuple[int, int]:
        return tb.bspline_surface_segments(self.grid(), *self.degree, self.object_tolerance(view), self.max_segments)

    def triangle_count(self, view: View | None = None) -> int:
        nu, nv = self.segments(view)
        return 2 * nu * nv


class Curve(SmoothShape):
    type: Literal["curve"] = Field(default="curve", description="`curve`: a Bézier chain or a B-spline, as a tube or a ribbon")
    control_points: list[Vec3] = Field(min_length=2, description="the centre line's control points, object space")
    basis: Literal["bezier", "bspline"] = Field(
        default="bezier",
        description="bezier: a chain of Bézier pieces of `degree` sharing end points (degree·k + 1 points); "
        "bspline: one B-spline of `degree` on open uniform knots",
    )
    degree: int = Field(default=3, ge=1, le=7, description="the pieces' (or the B-spline's) degree")
    width: float = Field(gt=0.0, description="the tube's diameter or the ribbon's width, world units before `transform`")
    geometry: Literal["tube", "ribbon"] = Field(default="tube", description="tube: a swept circle; ribbon: a flat strip")
    sides: int = Field(default=8, ge=3, le=64, description="a tube's vertices around its circle")
    facing: Literal["camera", "normal"] = Field(
        default="camera", description="a ribbon's orientation: turned to the camera, or perpendicular to `normal`"
    )
    normal: Vec3 | None = Field(default=None, description="with facing normal: the ribbon's normal direction (object space)")

    @model_validator(mode="after")
    def _check(self, info: ValidationInfo) -> Curve:
        n, p = len(self.control_points), self.degree
        limit = limits_of(info).max_inline_vertices
        bound = limits_of(info).max_coordinate
        if self.width > bound:  # (1e300 made the tube's vertices inf: the BVH build refused them, every tile failed)
            raise ValueError(f"width: {self.width:g} is beyond the limit max_coordinate={bound} (world units)")
        if n > limit:
            raise ValueError(f"control_points: {n} points exceed the limit max_inline_vertices={limit}")
        if self.basis == "bezier" and (n - 1) % p:
            raise ValueError(f"control_points: a Bézier chain of degree {p} has degree·k + 1 points (got {n})")
        if self.basis == "bspline":
            if n < p + 1:
                raise ValueError(f"control_points: a B-spline of degree {p} needs at least {p + 1} points (got {n})")
            if n - p > self.max_segments:
                raise ValueError(f"max_segments: {self.max_segments} is fewer than the curve's {n - p} knot spans")
        if self.geometry == "ribbon" and self.facing == "normal":
            if self.normal is None or math.hypot(*self.normal) == 0.0:
                raise ValueError("normal: a ribbon facing a normal needs a non-zero normal")
        return self

    def world_points(self) -> np.ndarray:
        return np.asarray(self.control_points, np.float64)

    def segments(self, view: View | None = None) -> list[int]:
        """Segments per Bézier piece (one entry for a B-spline)."""
        tol, p = self.object_tolerance(view), self.world_points()
        if self.basis == "bspline":
            return [tb.bspline_curve_segments(p, self.degree, tol, self.max_segments)]
        return tb.bezier_curve_segments(p, self.degree, tol, self.max_segments)

    def triangle_count(self, view: View | None = None) -> int:
        n = sum(self.segments(view))
        return 2 * n * (self.sides if self.geometry == "tube" else 1)


class Terrain(ShapeBase):
    type: Literal["terrain"] = Field(default="terrain", description="`terrain`: a heightfield over scattered points, by Delaunay")
    points: list[Vec3] | None = Field(
        default=None,
        min_length=3,
        description="inline survey points (x, y, h): the vertex (x, h, y) of a y-up scene, triangulated over (x, y)",
    )
    file: str | None = Field(
        default=None, max_length=4096, description="a CSV (x,y,h per line) or .npy ((n, 3) array) of the points, relative to the scene file"
    )
    asset: Sha256 | None = Field(default=None, description="sha256 of an uploaded CSV or .npy of the points")
    format: Literal["csv", "npy"] | None = Field(default=None, description="format of `file` or `asset`")

    @model_validator(mode="after")
    def _check(self, info: ValidationInfo) -> Terrain:
        if sum(x is not None for x in (self.points, self.file, self.asset)) != 1:
            raise ValueError("give exactly one of points, file or asset")
        self.format = external_format(self.file, self.asset, self.format, ("csv", "npy"))  # type: ignore[assignment]
        if self.points is None:
            return self  # read and checked (count first) by service.scene.terrainfile
        limit = limits_of(info).max_inline_vertices
        if len(self.points) > limit:
            raise ValueError(f"points: {len(self.points)} exceed the limit max_inline_vertices={limit}")
        xy = np.asarray(self.points, np.float64)[:, :2]
        s = np.linalg.svd(xy - xy.mean(0), compute_uv=False)
        if s[-1] <= 1e-9 * max(float(s[0]), 1e-300):
            raise ValueError("points: the (x, y) are all on one line; a terrain needs an area")
        return self

    def triangle_count(self, view: View | None = None) -> int:
        """At most 2n − 5 (n points; exactly 2n − 2 − h with h on the hull, in general position); 0 for a
        file or asset, counted once read (service.scene.terrainfile)."""
        if self.points is None:
            return 0
        return max(1, 2 * len(self.points) - 5)


TESSELLATED = (BezierPatches, BSplineSurface, Curve, Terrain)


Shape = Annotated[
    Mesh | Sphere | Rectangle | Disk | Quad | Box | BezierPatches | BSplineSurface | Curve | Terrain, Field(discriminator="type")
]
