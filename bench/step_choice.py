"""The shutter's step choice and the contract's check on many moving shapes, without rendering.

``python -m bench.step_choice [--disks 400] [--frames 8] [--triangles 2000]``: the scene of
``bench.motion_blur --cases disks`` (``--disks`` tilted disks on rotate-and-translate tracks over a sheet),
its frame 2's `worker.motion_blur.shutter_steps` (K, seconds) and `service.scene.timeline.shutter_problems`
over ``--frames`` frames (seconds, and per frame). Run it with PYTHONPATH at another checkout to compare.
``--lights N`` adds N keyed lights (alternately point and spot, their positions and intensities keyed linearly
over frame 2's shutter) and prints the keyed lights' own step choice, `light_steps` (K, median seconds of 5).
"""

from __future__ import annotations

import argparse
import statistics
import time

from bench.motion_blur import scene
from service.scene import Scene
from service.scene.timeline import scene_at, shutter_problems
from worker.motion_blur import light_steps, shutter_steps


def keyed_lights(doc: dict, n: int) -> None:
    """Add ``n`` lights to ``doc``, alternately point and spot, each with a linear position and intensity track
    over frame 2's shutter (0.25..0.75)."""
    for i in range(n):
        li = len(doc.get("lights", []))
        x = -1.0 + 2.0 * i / max(n - 1, 1)
        spot = {"type": "spot", "target": [x, 0.0, 0.0]} if i % 2 else {"type": "point"}
        doc.setdefault("lights", []).append({**spot, "position": [x, 0.5, 2.0], "intensity": 0.1})
        ramps = {"position": ([x, 0.5, 2.0], [x, -0.5, 2.0]), "intensity": ([0.1] * 3, [0.3, 0.2, 0.1])}
        for field, (a, b) in ramps.items():
            keys = [{"frame": 2.25, "value": a}, {"frame": 2.75, "value": b}]
            doc["animation"]["tracks"].append({"target": f"lights[{li}].{field}", "keys": keys})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--disks", type=int, default=400)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--triangles", type=int, default=2000)
    ap.add_argument("--lights", type=int, default=0)
    a = ap.parse_args()
    doc = scene(a.triangles, a.disks, 4, 32, (0.25, 0.75), disks=True)
    if a.lights:
        keyed_lights(doc, a.lights)
    doc["animation"]["end"] = max(2, a.frames)
    sc = Scene.model_validate(doc)
    still = scene_at(sc, 2)
    t = time.perf_counter()
    steps = shutter_steps(still)
    choice = time.perf_counter() - t
    t = time.perf_counter()
    problems = shutter_problems(sc)
    check = time.perf_counter() - t
    k = len(steps) if steps is not None else 0
    if a.lights:
        times = []
        for _ in range(5):
            t = time.perf_counter()
            lk = light_steps(still)
            times.append(time.perf_counter() - t)
        print(f"lights={a.lights} light_steps_K={lk} light_steps_s={statistics.median(times):.4f}")
    print(f"K={k} shutter_steps_s={choice:.3f} shutter_problems_s={check:.3f} per_frame={check / a.frames:.3f} problems={problems}")


if __name__ == "__main__":
    main()
