"""How long the host-side geometry takes: tessellation, subdivision, triangulation, and the count before them.

    python -m bench.tessellation

For each case: the triangles, the contract's count time (what the API pays per
scene, before any geometry) and the worker's generation time (`worker.tessellation`),
medians of ``--repeat`` runs. Figures only, no assertions.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

from service.scene import validate_scene
from worker.tessellation import tessellate_shape

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def cases() -> dict[str, dict]:
    teapot = json.loads((EXAMPLES / "teapot-bezier.json").read_text())
    pot = next(s for s in teapot["shapes"] if s.get("name") == "teapot")
    cube = {"type": "mesh", "vertices": [[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]}
    cube["quads"] = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    rng = np.random.default_rng(0)
    pts = rng.random((100_000, 3)).tolist()
    hair = {
        "type": "curve",
        "basis": "bspline",
        "control_points": rng.normal(size=(400, 3)).tolist(),
        "width": 0.01,
        "sides": 6,
        "max_segments": 1024,
    }
    out = {}
    for tol in (0.01, 0.001):
        out[f"teapot 32 patches, tolerance {tol}"] = dict(pot, tolerance=tol, pixel_tolerance=None, max_segments=256)
    for n in (4, 6, 8):
        out[f"Catmull-Clark cube, {n} levels"] = dict(cube, subdivide=n)
    out["Delaunay terrain, 100k points"] = {"type": "terrain", "points": pts}
    out["B-spline tube, 400 points"] = hair
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    base = json.loads((EXAMPLES / "teapot-bezier.json").read_text())
    print(f"{'case':42s} {'triangles':>10s} {'count ms':>9s} {'make ms':>9s}")
    for name, shape in cases().items():
        scene = validate_scene(dict(base, shapes=[shape]))
        s = scene.shapes[0]
        count_t, make_t = [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            n = s.triangle_count(scene.view()) if s.type != "mesh" else s.triangle_count()
            count_t.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            _, f, _, _ = tessellate_shape(s, scene)
            make_t.append(time.perf_counter() - t0)
        print(f"{name:42s} {len(f):10d} {1e3 * statistics.median(count_t):9.2f} {1e3 * statistics.median(make_t):9.1f}  (counted {n})")


if __name__ == "__main__":
    main()
