"""Writes the smooth-surface examples: ``python examples/make_surfaces.py`` (docs/surfaces.md).

* ``teapot-bezier.json``     the Utah teapot's 32 Bézier patches (``surfaces/teapot.bpt``, public domain),
                             in the teapot format (vertices + 0-based patch indices), on a floor,
                             lit by a 3200 K blackbody sphere.
* ``subdivision.json``       a cube (quads) at 0, 1 and 3 Catmull-Clark levels, the last with a creased top.
* ``terrain-delaunay.json``  400 scattered survey points (a seeded random set of hills) as a Delaunay terrain.
* ``curves.json``            hair-like B-spline tubes and camera-facing ribbons, a Bézier cable, a B-spline sheet.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def read_bpt(path: Path) -> tuple[list[list[float]], list[list[int]]]:
    """(control points, 0-based patch indices) of a .bpt file (1-based indices, as Newell's data is)."""
    rows = [line.strip() for line in path.read_text().splitlines() if line.strip() and not line.startswith("#")]
    n = int(rows[0])
    patches = [[int(i) - 1 for i in r.split(",")] for r in rows[1 : 1 + n]]
    m = int(rows[1 + n])
    points = [[float(c) for c in r.split(",")] for r in rows[2 + n : 2 + n + m]]
    return points, patches


def base(name: str, eye, target, fov=35.0, width=320, height=240) -> dict:
    return {
        "name": name,
        "camera": {"eye": list(eye), "target": list(target), "up": [0.0, 1.0, 0.0], "fov": fov},
        "film": {"width": width, "height": height, "tile_size": 32, "filter": {"type": "gaussian", "sigma": 0.5, "radius": 1.5}},
        "integrator": {"type": "path", "spp": 32, "max_depth": 6, "rr_depth": 4, "seed": 1},
        "materials": {"floor": {"type": "diffuse", "reflectance": {"spectrum": [[400, 0.35], [550, 0.5], [700, 0.6]]}}},
        "shapes": [{"name": "floor", "type": "rectangle", "material": "floor", "transform": [{"scale": 8}, {"rotate_x": -90}]}],
        "lights": [{"type": "environment", "radiance": {"blackbody": 9000, "scale": 0.25}}],
    }


def teapot() -> dict:
    points, patches = read_bpt(HERE / "surfaces" / "teapot.bpt")
    d = base("utah-teapot", (0.0, 2.4, 5.2), (0.0, 0.8, 0.0))
    d["materials"]["porcelain"] = {"type": "blinn_phong", "kd": [0.55, 0.12, 0.08], "ks": 0.3, "exponent": 80}
    d["shapes"].append(
        {
            "name": "teapot",
            "type": "bezier_patches",
            "vertices": points,
            "patch_indices": patches,
            "tolerance": 0.002,
            "pixel_tolerance": 0.5,
            "material": "porcelain",
            "transform": [{"rotate_x": -90}, {"scale": 0.5}],
        }
    )
    d["shapes"].append(
        {"name": "lamp", "type": "sphere", "center": [2.0, 4.0, 2.5], "radius": 0.5, "emission": {"blackbody": 3200, "scale": 20}}
    )
    return d


CUBE_V = [[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
CUBE_Q = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]


def subdivision() -> dict:
    d = base("catmull-clark", (0.0, 3.0, 9.0), (0.0, 0.7, 0.0))
    d["materials"]["clay"] = {"type": "diffuse", "reflectance": [0.7, 0.55, 0.4]}
    for x, levels, creases in ((-2.2, 0, None), (0.0, 1, None), (2.2, 3, [[2, 3], [3, 7], [7, 6], [6, 2]])):
        shape = {"type": "mesh", "vertices": CUBE_V, "quads": CUBE_Q, "subdivide": levels, "material": "clay"}
        if creases:
            shape["creases"] = creases
        shape["transform"] = [{"scale": 0.8}, {"rotate_y": 30}, {"translate": [x, 0.8, 0]}]
        d["shapes"].append(shape)
    d["shapes"].append(
        {"name": "lamp", "type": "sphere", "center": [-2, 5, 4], "radius": 0.6, "emission": {"blackbody": 5000, "scale": 15}}
    )
    return d


def terrain() -> dict:
    rng = np.random.default_rng(16)
    xy = rng.uniform(-3, 3, size=(400, 2))
    hills = [((-1.0, 0.5), 1.2, 1.0), ((1.5, -1.0), 0.8, 0.7), ((0.5, 1.8), 0.6, 0.6)]
    h = sum(a * np.exp(-((xy[:, 0] - cx) ** 2 + (xy[:, 1] - cy) ** 2) / (2 * s * s)) for (cx, cy), a, s in hills)
    points = np.round(np.column_stack([xy, h]), 4).tolist()
    d = base("delaunay-terrain", (0.0, 4.5, 7.0), (0.0, 0.3, 0.0))
    d["shapes"] = []  # the terrain is the ground
    d["materials"]["grass"] = {
        "type": "diffuse",
        "reflectance": {"spectrum": [[400, 0.05], [500, 0.1], [550, 0.35], [600, 0.15], [700, 0.1]]},
    }
    d["shapes"].append({"name": "survey", "type": "terrain", "points": points, "material": "grass"})
    d["shapes"].append({"name": "sun", "type": "sphere", "center": [4, 8, 3], "radius": 1.0, "emission": {"blackbody": 5800, "scale": 30}})
    return d


def curves() -> dict:
    rng = np.random.default_rng(3)
    d = base("curves", (0.0, 1.6, 4.5), (0.0, 0.8, 0.0))
    d["materials"]["hair"] = {"type": "blinn_phong", "kd": [0.25, 0.12, 0.05], "ks": 0.2, "exponent": 40}
    d["materials"]["cable"] = {"type": "blinn_phong", "kd": [0.05, 0.05, 0.05], "ks": 0.3, "exponent": 100}
    for i in range(24):
        root = np.array([rng.uniform(-1.2, 1.2), 0.0, rng.uniform(-0.4, 0.4)])
        bend = rng.normal(size=3) * [0.3, 0.0, 0.3]
        pts = [root + [0, 0, 0], root + [0, 0.5, 0] + 0.3 * bend, root + [0, 1.0, 0] + bend, root + [0, 1.4, 0] + 1.6 * bend]
        geometry = {"geometry": "tube", "sides": 6} if i % 2 else {"geometry": "ribbon", "facing": "camera"}
        d["shapes"].append(
            {
                "type": "curve",
                "basis": "bspline",
                "degree": 3,
                "control_points": np.round(pts, 4).tolist(),
                "width": 0.02,
                "material": "hair",
                **geometry,
            }
        )
    cable = [[-2.0, 0.05, 0.8], [-1.0, 1.2, 0.8], [0.0, -0.3, 0.8], [1.0, 0.4, 0.8], [1.5, 0.9, 0.8], [2.0, 0.3, 0.8], [2.5, 0.05, 0.8]]
    d["shapes"].append({"name": "cable", "type": "curve", "control_points": cable, "width": 0.06, "sides": 12, "material": "cable"})
    grid = [[[x, 0.15 * np.sin(2 * x + z), z - 1.2] for z in np.linspace(-0.5, 0.5, 4)] for x in np.linspace(-2, 2, 6)]
    d["shapes"].append(
        {
            "name": "sheet",
            "type": "bspline_surface",
            "control_points": np.round(grid, 4).tolist(),
            "degree": [3, 2],
            "transform": [{"translate": [0, 0.2, 0]}],
        }
    )
    d["shapes"].append(
        {"name": "lamp", "type": "sphere", "center": [1, 4, 3], "radius": 0.5, "emission": {"spectrum": [[400, 1], [700, 1]], "scale": 30}}
    )
    return d


def main() -> None:
    for name, scene in (("teapot-bezier", teapot()), ("subdivision", subdivision()), ("terrain-delaunay", terrain()), ("curves", curves())):
        (HERE / f"{name}.json").write_text(json.dumps(scene, indent=1) + "\n")


if __name__ == "__main__":
    main()
