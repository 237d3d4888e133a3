"""The lights' part of scene preparation on a mesh that emits (one light per triangle), without rendering.

``python -m bench.emitting_mesh [--triangles 400000] [--rounds 3]``: the alias table of that many random
weights by the C loop (worker/bvh/_refit.c ``alias_fill``) and by the Python fallback, interleaved, their
medians and whether the tables are the same bytes; then compile_scene of a displaced sphere of that many
emitting triangles (bench/meshes.py, written once as a PLY to a temporary folder), its median. Run it
with PYTHONPATH at another checkout to compare compile_scene (the alias lines need ``alias_fill``).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.meshes import displaced_sphere, write_ply
from service.scene import validate_scene
from worker import scene_compile
from worker.assets import AssetSource


def alias_seconds(weights: np.ndarray, fill) -> tuple[float, np.ndarray]:
    saved = scene_compile._compiled_alias_fill
    scene_compile._compiled_alias_fill = fill
    try:
        t = time.perf_counter()
        table = scene_compile.alias_table(weights)
        return time.perf_counter() - t, table
    finally:
        scene_compile._compiled_alias_fill = saved


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--triangles", type=int, default=400_000)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    compiled = getattr(scene_compile, "_compiled_alias_fill", None)
    if compiled is not None:
        weights = np.random.default_rng(1).random(a.triangles)
        py, c, same = [], [], True
        for _ in range(a.rounds):
            t_py, table_py = alias_seconds(weights, None)
            t_c, table_c = alias_seconds(weights, compiled)
            py.append(t_py)
            c.append(t_c)
            same = same and table_py.tobytes() == table_c.tobytes()
        print(f"alias_table n={a.triangles}: python {statistics.median(py):.3f} s, C {statistics.median(c):.4f} s, same bytes: {same}")
    with tempfile.TemporaryDirectory() as tmp:
        write_ply(Path(tmp) / "emitter.ply", *displaced_sphere(a.triangles))
        scene = validate_scene(
            {
                "camera": {"type": "perspective", "eye": [0, 0, 5], "target": [0, 0, 0], "fov": 40},
                "film": {"width": 16, "height": 16},
                "integrator": {"type": "path", "spp": 1},
                "shapes": [{"type": "mesh", "file": "emitter.ply", "emission": [1, 2, 3]}],
                "lights": [{"type": "environment", "radiance": [0.2, 0.3, 0.4]}],
            }
        )
        times = []
        for _ in range(a.rounds):
            t = time.perf_counter()
            cs = scene_compile.compile_scene(scene, AssetSource(tmp))
            times.append(time.perf_counter() - t)
        print(f"compile_scene: {cs.n_lights} lights, median {statistics.median(times):.3f} s")


if __name__ == "__main__":
    main()
