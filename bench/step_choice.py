"""The shutter's step choice and the contract's check on many moving shapes, without rendering.

``python -m bench.step_choice [--disks 400] [--frames 8] [--triangles 2000]``: the scene of
``bench.motion_blur --cases disks`` (``--disks`` tilted disks on rotate-and-translate tracks over a sheet),
its frame 2's `worker.motion_blur.shutter_steps` (K, seconds) and `service.scene.timeline.shutter_problems`
over ``--frames`` frames (seconds, and per frame). Run it with PYTHONPATH at another checkout to compare.
"""

from __future__ import annotations

import argparse
import time

from bench.motion_blur import scene
from service.scene import Scene
from service.scene.timeline import scene_at, shutter_problems
from worker.motion_blur import shutter_steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--disks", type=int, default=400)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--triangles", type=int, default=2000)
    a = ap.parse_args()
    doc = scene(a.triangles, a.disks, 4, 32, (0.25, 0.75), disks=True)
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
    print(f"K={k} shutter_steps_s={choice:.3f} shutter_problems_s={check:.3f} per_frame={check / a.frames:.3f} problems={problems}")


if __name__ == "__main__":
    main()
