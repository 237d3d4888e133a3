"""Limits checked on the parsed JSON, before any model is built.

Building the pydantic models of a scene costs time in proportion to its size:
100,001 spheres took seconds of API CPU only to be refused for being too
many. So what the limits bound is counted first, in cheap passes: the nesting
depth (``max_json_depth``; a scene 1,000 levels deep would otherwise reach
Python's recursion limit) on the JSON text, then, on the plain document that
``json.loads`` returned, the shapes, spheres, lights, inline triangles and vertices,
the animation's keys, and the voxels a raw volume's ``dims`` state. Triangles include what a shape will
become: a mesh's faces × 4 per ``subdivide`` level (`Mesh.triangle_count`), and
the cut of a smooth shape or terrain, counted by its own model's
``triangle_count`` (that one shape's model is built: its control points are
few beside the triangles they make, and the count needs them). A document over a limit is
refused with the same messages the models would give, and no model is built.

The pass is tolerant: a part of the wrong type is skipped here and reported by
the models. Counts that need the assets (their triangles, voxels and texels)
are the API's, once the scene parses (`service.submission`).
"""

from __future__ import annotations

import math
import re
from functools import lru_cache
from typing import Any

import numpy as np

from .limits import Limits

_TESSELLATED = frozenset({"bezier_patches", "bspline_surface", "curve", "terrain"})

_TRIANGLES_OF = {"rectangle": 2, "disk": 2, "quad": 2, "box": 12}

# Every byte but brackets and quotes (what the depth count needs of a JSON text).
_NOT_STRUCTURE = bytes(b for b in range(256) if b not in b'[]{}"')
_STRINGS = re.compile(rb'"[^"]*"')


def depth_message(max_depth: int) -> str:
    return f"scene: nested deeper than {max_depth} levels of arrays and objects (the limit max_json_depth)"


def json_depth(text: str) -> int:
    """The deepest nesting of arrays and objects in ``text``, which must be valid JSON.

    Counted on the text, not the parsed tree (a walk over 2 million vertex lists is
    seconds of Python): escapes are dropped (``\\\\`` pairs first, then ``\\"``), so
    every string is a plain ``"..."`` that a regular expression removes; what is left
    of the brackets is summed (+1 to open, -1 to close) and its running maximum taken.
    """
    text = text.replace("\\\\", "").replace('\\"', "")
    residue = _STRINGS.sub(b"", text.encode("utf-8").translate(None, _NOT_STRUCTURE))
    residue = residue.translate(None, b'"')
    if not residue:
        return 0
    steps = np.frombuffer(residue, np.uint8)
    return int(np.cumsum(np.where((steps == 0x5B) | (steps == 0x7B), 1, -1), dtype=np.int64).max())


def json_depth_problem(text: str, max_depth: int) -> str | None:
    """Why the valid JSON ``text`` is nested too deep, or None."""
    return depth_message(max_depth) if json_depth(text) > max_depth else None


def _mesh_triangles(indices: Any, quads: Any, subdivide: Any) -> int:
    """`Mesh.triangle_count` on the raw document (parts of the wrong type count 0: the models report them)."""
    t = len(indices) if isinstance(indices, list) else 0
    q = len(quads) if isinstance(quads, list) else 0
    if type(subdivide) is int and 1 <= subdivide <= 64:
        return 2 * (3 * t + 4 * q) * 4 ** (subdivide - 1)
    return t + 2 * q


@lru_cache(maxsize=1)
def _shape_adapter():
    from pydantic import TypeAdapter

    from .shapes import Shape

    return TypeAdapter(Shape)


def _tessellated_triangles(shape: dict, data: dict, limits: Limits) -> int:
    """The triangles a smooth shape or terrain becomes, from its model; 0 where it does not validate (reported later)."""
    from pydantic import ValidationError

    from .camera import Camera
    from .shapes import View

    try:
        model = _shape_adapter().validate_python(shape, context={"limits": limits})
    except (ValidationError, ValueError, TypeError):
        return 0
    view = None
    camera, film = data.get("camera"), data.get("film")
    size = [film.get(k) for k in ("width", "height")] if isinstance(film, dict) else []
    if isinstance(camera, dict) and len(size) == 2 and all(type(v) is int and v >= 1 for v in size):
        try:
            cam = Camera.model_validate(camera, context={"limits": limits})
            view = View(cam.eye, *cam.pixel_span(int(size[0] or 1), int(size[1] or 1)))
        except (ValidationError, ValueError, TypeError):
            view = None
    return model.triangle_count(view)


def count_problems(data: Any, limits: Limits) -> list[str]:
    """The limits the document exceeds, counted on the JSON (empty when none, or when it is not an object)."""
    if not isinstance(data, dict):
        return []
    errors: list[str] = []
    shapes = data.get("shapes")
    if isinstance(shapes, list):
        if len(shapes) > limits.max_shapes:
            errors.append(f"shapes: {len(shapes)} shapes exceed the limit max_shapes={limits.max_shapes}")
        spheres = triangles = 0
        for i, shape in enumerate(shapes):
            if not isinstance(shape, dict):
                continue
            kind = shape.get("type")
            if kind == "sphere":
                spheres += 1
            elif kind == "mesh":
                vertices, indices = shape.get("vertices"), shape.get("indices")
                if isinstance(vertices, list) and len(vertices) > limits.max_inline_vertices:
                    errors.append(
                        f"shapes[{i}].vertices: {len(vertices)} exceeds the limit max_inline_vertices={limits.max_inline_vertices}"
                    )
                n = _mesh_triangles(indices, shape.get("quads"), shape.get("subdivide"))
                if shape.get("subdivide") and n > limits.max_triangles:
                    levels, limit = shape["subdivide"], limits.max_triangles
                    errors.append(f"shapes[{i}].subdivide: {levels} levels make {n} triangles, beyond the limit max_triangles={limit}")
                triangles += n
            elif isinstance(kind, str) and kind in _TESSELLATED:
                n = _tessellated_triangles(shape, data, limits)
                if n > limits.max_triangles:
                    field = "points" if kind == "terrain" else "tolerance"
                    errors.append(f"shapes[{i}].{field}: makes {n} triangles, beyond the limit max_triangles={limits.max_triangles}")
                triangles += n
            else:
                triangles += _TRIANGLES_OF.get(kind, 0) if isinstance(kind, str) else 0
        if spheres > limits.max_spheres:
            errors.append(f"shapes: {spheres} spheres exceed the limit max_spheres={limits.max_spheres}")
        if triangles > limits.max_triangles:
            errors.append(f"shapes: {triangles} triangles exceed the limit max_triangles={limits.max_triangles}")
    materials = data.get("materials")  # counted before a million of them are validated (~50 s, 3 GiB)
    if isinstance(materials, dict) and len(materials) > limits.max_materials:
        errors.append(f"materials: {len(materials)} materials exceed the limit max_materials={limits.max_materials}")
    lights = data.get("lights")
    if isinstance(lights, list) and len(lights) > limits.max_lights:
        errors.append(f"lights: {len(lights)} lights exceed the limit max_lights={limits.max_lights}")
    animation = data.get("animation")  # counted before a million keys are validated (20 s, 1.5 GiB for a 25 MB scene)
    tracks = animation.get("tracks") if isinstance(animation, dict) else None
    if isinstance(tracks, list):
        keys = sum(len(t["keys"]) for t in tracks if isinstance(t, dict) and isinstance(t.get("keys"), list))
        if keys > limits.max_animation_keys:
            errors.append(f"animation.tracks: {keys} keys exceed the limit max_animation_keys={limits.max_animation_keys}")
    volume = data.get("volume")
    dims = volume.get("dims") if isinstance(volume, dict) else None
    if isinstance(dims, list) and len(dims) == 3 and all(type(n) is int and n >= 1 for n in dims):
        n = math.prod(dims)
        if n > limits.max_volume_voxels:
            shape = "x".join(str(d) for d in dims)
            errors.append(f"volume.dims: {shape} = {n} voxels exceed the limit max_volume_voxels={limits.max_volume_voxels}")
    return errors
