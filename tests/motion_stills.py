"""One moving shape in front of a wall, and the average of stills that a motion-blurred frame must converge
to (the moving-disk and moving-ellipsoid tests)."""

from __future__ import annotations

import numpy as np

from service.scene import validate_scene
from service.scene.timeline import scene_at, scene_at_time
from tests.image_blocks import blocks
from worker.render import render_frame

FRAME = 2


def shape_in_front_of_a_wall(shape: dict, keys: list[dict], spp: int, shutter=(-0.5, 0.5), tile: int = 32, seed: int = 5) -> dict:
    """32×32 frames 1–3 of ``shape`` (keyed by ``keys`` on its transform) before a wall, lit by an environment
    and a point light; the camera's shutter ``shutter`` (frames, relative to the frame)."""
    return {
        "camera": {"eye": [0, 0, 5], "target": [0, 0, 0], "fov": 40, "shutter": {"open": shutter[0], "close": shutter[1]}},
        "film": {"width": 32, "height": 32, "tile_size": tile, "filter": {"type": "box", "radius": 0.5}},
        "integrator": {"type": "path", "spp": spp, "max_depth": 2, "seed": seed},
        "shapes": [shape, {"type": "rectangle", "transform": [{"scale": 3}, {"translate": [0, 0, -1]}]}],
        "lights": [{"type": "environment", "radiance": 1.0}, {"type": "point", "position": [1, 2, 3], "intensity": 6}],
        "animation": {"start": 1, "end": 3, "tracks": [{"target": "shapes[0].transform", "keys": keys}]},
    }


def render_at_frame(d: dict) -> np.ndarray:
    """Frame FRAME of the scene document, rendered in-process (float64 RGBA)."""
    return render_frame(scene_at(validate_scene(d), FRAME))[0].rgba.astype(np.float64)


def average_of_stills(d: dict, n: int = 24) -> np.ndarray:
    """The mean of ``n`` stills of ``d`` (its shutter closed) at evenly spaced times over [FRAME − ½, FRAME + ½],
    each with its own seed."""
    scene = validate_scene(d)
    out = []
    for j in range(n):
        still = scene_at_time(scene, FRAME - 0.5 + (j + 0.5) / n).model_copy(update={"animation": None})
        still = still.model_copy(update={"integrator": still.integrator.model_copy(update={"seed": 100 + j})})
        out.append(render_frame(still)[0].rgba.astype(np.float64))
    return np.mean(out, axis=0)


def block_error(image: np.ndarray, reference: np.ndarray, size: int = 4) -> float:
    """Mean absolute difference of ``size``² block means of the RGB channels."""
    return float(np.abs(blocks(image[..., :3], size) - blocks(reference[..., :3], size)).mean())
