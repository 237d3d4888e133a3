"""The lane tables: the lights and materials of scenes with at most LANE_TABLE_W of each,
one row per field and one column per light or material, so that a packet of paths
reads a field for all its lanes with one register permute instead of a gather
(kernels/core/lanes.cl: lane_table; written by worker/scene_compile.py: lane_tables).

Rows, in order (a field of n components takes n rows): the light record's fields
(LIGHT_P: triangle p0, point position, sphere centre; LIGHT_E1: triangle p1 - p0,
sphere radius in the first; LIGHT_E2: p2 - p0; LIGHT_N: the triangle's unit
normal), the alias table, and the material record's (type, flags, p0, p1, c0, c1, c2, coat).
"""

from __future__ import annotations

from .records import Constants

LANE_TABLE_W = 32

_ROWS = (
    ("LIGHT_TYPE", 1),
    ("LIGHT_INDEX", 1),
    ("LIGHT_FLAGS", 1),
    ("LIGHT_PMF", 1),
    ("LIGHT_LE", 3),
    ("LIGHT_AREA", 1),
    ("LIGHT_P", 3),
    ("LIGHT_E1", 3),
    ("LIGHT_E2", 3),
    ("LIGHT_N", 3),
    ("ALIAS_KEEP", 1),
    ("ALIAS_INDEX", 1),
    ("MAT_TYPE", 1),  # the material record's fields (materials.py: MATERIAL)
    ("MAT_FLAGS", 1),
    ("MAT_P0", 1),
    ("MAT_P1", 1),
    ("MAT_C0", 3),
    ("MAT_C1", 3),
    ("MAT_C2", 3),
    ("MAT_COAT", 1),
)


def _rows() -> dict[str, int]:
    out, at = {}, 0
    for name, n in _ROWS:
        out[f"LT_{name}"] = at
        at += n
    out["LT_MAT"] = out["LT_MAT_TYPE"]  # the first material row: scene_material's table
    out["LANE_TABLE_ROWS"] = at
    return out


ROWS = Constants(_rows(), "lane-table rows")
WIDTH = Constants({"LANE_TABLE_W": LANE_TABLE_W}, "lane-table columns")

FAMILY = (WIDTH, ROWS)
