"""Smooth shapes and subdivided meshes as object-space triangles (pure numpy and scipy).

One module per concept: `bezier` (Bernstein form, de Casteljau, patches),
`bspline` (Cox–de Boor surfaces), `subdivision` (Catmull-Clark), `curves`
(tubes and ribbons), `terrain` (Delaunay heightfields), `grid` (a parameter grid
as triangles). The segment counts come from the contract
(`service.scene.tessellation_bounds`, through each shape's ``segments``), so the
triangles made are the triangles the contract counted against the limits.

`tessellate_shape` is the one entry point the scene compiler calls
(worker/scene_compile.py): a shape in, an indexed mesh out, in object space
(the compiler applies the shape's transform as for any mesh).
"""

from __future__ import annotations

import numpy as np

from service.scene.shapes import BezierPatches, BSplineSurface, Curve, Mesh, Terrain
from service.scene.transforms import transform_points

from . import bezier, bspline, curves, subdivision, terrain

Tessellation = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # vertices (n, 3), indices (k, 3), normals (n, 3), uvs (n, 2)


def needs_tessellation(shape) -> bool:
    """True for the shapes `tessellate_shape` makes: smooth shapes, terrains, meshes with quads or ``subdivide``."""
    if isinstance(shape, Mesh):
        return shape.vertices is not None and (shape.subdivide > 0 or bool(shape.quads))
    return isinstance(shape, (BezierPatches, BSplineSurface, Curve, Terrain))


def tessellate_shape(shape, scene) -> Tessellation:
    """(vertices, indices, normals, uvs) of ``shape`` in object space; ``scene`` gives the camera (pixel tolerances, ribbons)."""
    view = scene.view()
    if isinstance(shape, Mesh):
        uvs = np.asarray(shape.uvs, np.float64) if shape.uvs is not None else None
        creases = np.asarray(shape.creases, np.int64) if shape.creases else None
        v, f, n, uv = subdivision.subdivide_mesh(shape.vertices, shape.indices, shape.quads, shape.subdivide, uvs, creases)
        if shape.subdivide == 0 and shape.normals is not None:
            n = np.asarray(shape.normals, np.float64)
        return v, f, n, (uv if uv is not None else np.zeros((len(v), 2)))
    if isinstance(shape, BezierPatches):
        return bezier.tessellate_patches(shape.nets(), shape.segments(view))
    if isinstance(shape, BSplineSurface):
        return bspline.tessellate_surface(shape.grid(), *shape.degree, *shape.segments(view))
    if isinstance(shape, Curve):
        pos, tan = curves.centre_line(shape.world_points(), shape.basis, shape.degree, shape.segments(view))
        if shape.geometry == "tube":
            return curves.tube(pos, tan, 0.5 * shape.width, shape.sides)
        if shape.facing == "normal":
            towards = np.asarray(shape.normal, np.float64)
        else:  # the eye in object space, seen from each sample
            eye = transform_points(np.linalg.inv(shape.matrix()), np.asarray([scene.camera.eye], np.float64))[0]
            towards = eye - pos
        return curves.ribbon(pos, tan, shape.width, towards)
    if isinstance(shape, Terrain):
        return terrain.tessellate_terrain(np.asarray(shape.points, np.float64))
    raise TypeError(type(shape))
