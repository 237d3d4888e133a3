"""What the animation contract costs the API: ``python -m bench.animation [--frames 24 240 2400]``.

For each frame count, the fly-through (examples/animation/flythrough.json,
its camera tracks stretched over the range) is validated as the submit route
does (`validate_scene`: every frame of the range evaluated and checked), and
one frame evaluated as `clfarm render --frame` does (`scene_at`). Printed: the
validation time with and without the animation block, the cost per frame, and
`scene_at`'s time. Best of 3 runs each, on whatever else this machine is doing.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path

from service.scene import validate_scene
from service.scene.timeline import scene_at

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "animation" / "flythrough.json"


def stretched(data: dict, frames: int) -> dict:
    """The example with its range 1..frames and its keys spread over it in the same proportions."""
    out = copy.deepcopy(data)
    old_end = out["animation"]["end"]
    out["animation"]["end"] = frames
    for track in out["animation"]["tracks"]:
        for key in track["keys"]:
            key["frame"] = 1 + (key["frame"] - 1) * (frames - 1) / (old_end - 1)
    return out


def best(fn, runs: int = 3) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, nargs="+", default=[24, 240, 2400])
    args = parser.parse_args()
    data = json.loads(EXAMPLE.read_text())
    still = copy.deepcopy(data)
    del still["animation"]
    base = best(lambda: validate_scene(still))
    print(f"validate_scene without animation: {base * 1e3:.1f} ms")
    for frames in args.frames:
        doc = stretched(data, frames)
        total = best(lambda doc=doc: validate_scene(doc))
        scene = validate_scene(doc)
        one = best(lambda scene=scene, frames=frames: scene_at(scene, frames // 2 + 1))
        print(
            f"{frames:6d} frames, {len(scene.animation.tracks)} tracks: validate {total * 1e3:8.1f} ms "
            f"({(total - base) / frames * 1e3:.3f} ms per frame), scene_at {one * 1e3:.2f} ms"
        )


if __name__ == "__main__":
    main()
