"""The cost of moving emitters under an open shutter (worker/light_motion.py, kernels/lights/light.cl).

``python -m bench.moving_emitters [--lamps 64] [--size 64] [--spp 16] [--rounds 5]``: ``--lamps`` emitting disks
(every other one a sphere) sliding and growing over a diffuse floor, frame 2 rendered with the shutter closed
(``still``: the frame's lamps) and open (``blur``: every lamp a moving light, sampled at each sample's time, and
moving in the BVH), interleaved round by round; prints each round's render seconds (after the scene's
preparation, with warm programs), the blur / still ratio, the process CPU seconds of each, and the medians.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from service.scene import validate_scene
from service.scene.timeline import scene_at


def scene(lamps: int, size: int, spp: int, shutter: tuple[float, float]) -> dict:
    rng = np.random.default_rng(3)
    shapes: list[dict] = [{"type": "rectangle", "transform": [{"scale": 4}], "material": {"type": "diffuse", "reflectance": 0.8}}]
    tracks = []
    dark = {"type": "diffuse", "reflectance": 0.0}
    for i in range(lamps):
        x, y = rng.uniform(-3, 3, 2)
        z = float(rng.uniform(0.4, 1.2))
        lamp: dict = {"type": "disk", "radius": 0.15, "flip_normals": True} if i % 2 == 0 else {"type": "sphere", "radius": 0.1}
        shapes.append({**lamp, "emission": [2.0, 2.0, 2.0], "material": dark})
        keys = [
            {"frame": f, "value": {"translate": [float(x) + 0.5 * (f - 2), float(y), z], "scale": 1 + 0.3 * (f - 2)}} for f in (1, 2, 3)
        ]
        tracks.append({"target": f"shapes[{i + 1}].transform", "keys": keys})
    return {
        "camera": {"eye": [0, -5, 6], "target": [0, 0, 0], "fov": 50, "shutter": {"open": shutter[0], "close": shutter[1]}},
        "film": {"width": size, "height": size, "tile_size": size},
        "integrator": {"type": "path", "spp": spp, "max_depth": 3, "seed": 1},
        "shapes": shapes,
        "animation": {"start": 1, "end": 3, "tracks": tracks},
    }


def render_seconds(doc: dict) -> tuple[float, float]:
    """(wall, CPU) seconds of rendering frame 2's tiles, after its preparation."""
    from service.imaging.assemble import FilmAccumulator
    from service.scene.tiles import tile_grid
    from worker.render import SceneRenderer

    sc = scene_at(validate_scene(doc), 2)
    r = SceneRenderer(sc)
    acc = FilmAccumulator(sc.film)
    wall, cpu = time.perf_counter(), time.process_time()
    for t in tile_grid(sc.film):
        acc.add(r.render_tile(t))
    return time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--lamps", type=int, default=64)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args()
    still, blur = scene(a.lamps, a.size, a.spp, (0.0, 0.0)), scene(a.lamps, a.size, a.spp, (-0.5, 0.5))
    render_seconds(still), render_seconds(blur)  # (the programs built once)
    ratios = []
    for k in range(a.rounds):
        s, b = render_seconds(still), render_seconds(blur)
        ratios.append(b[0] / s[0])
        print(f"round {k}: still {s[0]:.3f} s (cpu {s[1]:.2f}), blur {b[0]:.3f} s (cpu {b[1]:.2f}), blur/still {ratios[-1]:.2f}")
    print(f"median blur/still {statistics.median(ratios):.2f}")


if __name__ == "__main__":
    main()
