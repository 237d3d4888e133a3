"""Small scenes for the tests, built as plain dicts (the JSON users write)."""

from __future__ import annotations

import copy


def camera(eye, target, fov=40.0, up=(0.0, 1.0, 0.0)):
    return {"eye": list(eye), "target": list(target), "up": list(up), "fov": fov}


def scene(
    shapes,
    lights=(),
    width=16,
    height=16,
    spp=16,
    max_depth=8,
    rr_depth=5,
    tile_size=16,
    filter=None,
    cam=None,
    materials=None,
    seed=0,
    sampler=None,
):
    d = {
        "name": "test",
        "camera": cam or camera((0, 0, 3), (0, 0, 0)),
        "film": {"width": width, "height": height, "tile_size": tile_size, "filter": filter or {"type": "box", "radius": 0.5}},
        "integrator": {"type": "path", "spp": spp, "max_depth": max_depth, "rr_depth": rr_depth, "seed": seed},
        "materials": materials or {},
        "shapes": list(shapes),
        "lights": list(lights),
    }
    if sampler:
        d["integrator"]["sampler"] = sampler
    return copy.deepcopy(d)


def cornell_path():
    from pathlib import Path

    return Path(__file__).resolve().parents[1] / "examples" / "cornell-box.json"
