"""Which (u, v) an imported Mitsuba shape holds, and turning a checkerboard to it.

clfarm keeps a mesh file's texture coordinates as the file has them; Mitsuba's
loaders do not all do so. Measured with Mitsuba 3.9.1 (``si.uv`` at a ray hit)
and read in its sources:

* ``obj``: Mitsuba reads ``vt u v`` as (u, 1 − v) (src/shapes/obj.cpp), clfarm as
  (u, v): clfarm's v′ = 1 − v.
* ``ply``: both take the file's (u, v): the same.
* ``rectangle`` kept as clfarm's rectangle: the same (u, v) = ((x + 1)/2, (y + 1)/2).
  With a bitmap it becomes a two-triangle mesh whose uvs are turned (v′ = 1 − v),
  so that the bitmap's rows land where Mitsuba's do (`mitsuba_plugins.texture`).
* ``disk``: the same polar (u, v); with a bitmap it is mirrored in its own y,
  which turns v (v′ = 1 − v) for the same reason.
* ``cube``, ``sphere``: a different parameterisation altogether (a warning).

A bitmap is written for the turned v (its offset 1 − s_v − t_v). A checkerboard is
written for Mitsuba's v; on a turned shape it becomes `turned_checkerboard`, so a
material shared by shapes of both kinds is held twice (`TURNED_SUFFIX`).
"""

from __future__ import annotations

import copy

TURNED_SUFFIX = "-v-turned"
"""The name of a named material's copy for the shapes whose v is turned."""


def turns_v(shape_type: str, bitmap_textured: bool) -> bool:
    """Whether clfarm's v on this imported shape is 1 − Mitsuba's v (see the module's list)."""
    if shape_type == "obj":
        return True
    if shape_type in ("rectangle", "disk"):
        return bitmap_textured  # a bitmap turns them: the rectangle becomes a mesh, the disk is mirrored
    return False


def turned_checkerboard(tex: dict) -> dict:
    """The clfarm checkerboard that reads on v′ = 1 − v what ``tex`` reads on v.

    Mitsuba's checkerboard (2×2 checks) is color0 where frac(x) > ½ equals frac(y) > ½, at
    (x, y) = (s_u·u + t_u, s_v·v + t_v). On v′: y = s_v − s_v·v′ + t_v = −y′ with y′ = s_v·v′ − s_v − t_v,
    and frac(−y′) > ½ exactly where frac(y′) < ½ (off the checks' edges): the v half of the
    test flips, which swaps the two colours. So: offset v −s_v − t_v, color0 and color1 swapped.
    """
    scale_v = tex.get("scale", [1.0, 1.0])[1]
    offset_u, offset_v = tex.get("offset", [0.0, 0.0])
    out = {**tex, "color0": tex["color1"], "color1": tex["color0"]}
    out["offset"] = [offset_u, -scale_v - offset_v]
    return out


def turned_material(material: dict) -> dict:
    """A copy of the material with every checkerboard in it (nested ones too) turned for v′ = 1 − v."""
    out = copy.deepcopy(material)
    _turn_in_place(out)
    return out


def has_checkerboard(material) -> bool:
    """Whether a checkerboard lies anywhere in the material."""
    if isinstance(material, dict):
        return material.get("type") == "checkerboard" or any(has_checkerboard(v) for v in material.values())
    if isinstance(material, list):
        return any(has_checkerboard(v) for v in material)
    return False


def _turn_in_place(node) -> None:
    if isinstance(node, dict):
        for key, value in node.items():
            if isinstance(value, dict) and value.get("type") == "checkerboard":
                node[key] = turned_checkerboard(value)
            else:
                _turn_in_place(value)
    elif isinstance(node, list):
        for value in node:
            _turn_in_place(value)


def material_for_turned_shape(material, materials: dict, copies: dict[str, str]):
    """The material (inline dict or a name into ``materials``) for a shape whose v is turned.

    An inline one is turned itself; a named one gets one shared copy under NAME + `TURNED_SUFFIX`
    (added to ``materials`` the first time; ``copies`` maps each name to its copy's), so that the
    shapes that keep Mitsuba's v still read the original."""
    if not isinstance(material, str):
        return turned_material(material) if has_checkerboard(material) else material
    if not has_checkerboard(materials[material]):
        return material
    if material not in copies:
        name = material + TURNED_SUFFIX
        while name in materials:
            name += TURNED_SUFFIX  # the file has an id of this name already
        materials[name] = turned_material(materials[material])
        copies[material] = name
    return copies[material]
