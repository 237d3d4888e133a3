"""The contract's check of a long camera animation under an open shutter, without rendering.

``python -m bench.sequence_check [--frames 10000]``: the panning scene of tests/test_camera_motion_steps.py
with its camera's target on a catmull_rom key every frame (the red team's case: every frame's shutter moves the
camera), `validate_scene` timed (seconds, and ms per frame). Run it with PYTHONPATH at another checkout to compare
(main before the sequence check: ~12 ms a frame, 10 000 frames ~120 s; with it ~0.2 ms, ~2 s).
"""

from __future__ import annotations

import argparse
import time

from service.scene import SceneError, validate_scene
from tests.test_camera_motion_steps import panning


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=10000)
    a = ap.parse_args()
    d = panning(4)
    keys = [{"frame": f, "value": [float(i % 7), 0.0, -4.0 + (i % 3)]} for i, f in enumerate(range(1, a.frames + 1))]
    d["animation"] = {"start": 1, "end": a.frames, "tracks": [{"target": "camera.target", "interpolation": "catmull_rom", "keys": keys}]}
    t = time.perf_counter()
    try:
        validate_scene(d)
        result = "accepted"
    except SceneError as e:
        result = e.messages[0]
    dt = time.perf_counter() - t
    print(f"frames={a.frames} validate_s={dt:.2f} ms_per_frame={1e3 * dt / a.frames:.3f} {result}")


if __name__ == "__main__":
    main()
