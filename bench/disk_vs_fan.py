"""approximated.xml's emitting disk: clfarm's exact `disk` against the 256-triangle fan it was imported as before.

``python -m bench.disk_vs_fan [SPP]`` imports tests/data/import/mitsuba/approximated.xml, renders it as imported
(the disk exact) and with the disk replaced by the old fan (its corners on a circle widened so that the fan's area is
the disk's), seeds 0, 1, 2 interleaved, and prints each render's channel means over Mitsuba 3's reference and its
16×16 block errors (mean, worst; the measure of tests/test_import_mitsuba_reference.py) and its time (prepare and
render, after a warm-up render of each so that no kernel build is counted), then the medians.
"""

from __future__ import annotations

import copy
import math
import sys
import time
from pathlib import Path

import numpy as np

FOLDER = Path(__file__).resolve().parent.parent / "tests" / "data" / "import" / "mitsuba"
SEGMENTS = 256


def fan() -> dict:
    """The old import of Mitsuba's unit disk: a fan of SEGMENTS triangles of area π."""
    r = math.sqrt(2.0 * math.pi / (SEGMENTS * math.sin(2.0 * math.pi / SEGMENTS)))
    a = np.linspace(0.0, 2.0 * math.pi, SEGMENTS, endpoint=False)
    verts = [[0.0, 0.0, 0.0]] + [[r * math.cos(x), r * math.sin(x), 0.0] for x in a]
    return {"vertices": verts, "indices": [[0, 1 + i, 1 + (i + 1) % SEGMENTS] for i in range(SEGMENTS)]}


def block_errors(ours: np.ndarray, ref: np.ndarray, k: int = 16) -> np.ndarray:
    h, w, c = ref.shape

    def means(a):
        return a[: h // k * k, : w // k * k].reshape(h // k, k, w // k, k, c).mean(axis=(1, 3))

    return np.abs(means(ours) - means(ref)) / (means(ref) + 0.05)


def main(spp: int) -> None:
    import OpenImageIO as oiio

    from service.importers import Options, import_path
    from service.scene import validate_scene
    from worker.assets import AssetSource
    from worker.render import render_frame

    ref = np.asarray(oiio.ImageBuf(str(FOLDER / "approximated.exr")).get_pixels(oiio.FLOAT), np.float64)[..., :3]
    disk = import_path(FOLDER / "approximated.xml", options=Options(spp=spp))[0].scene
    fanned = copy.deepcopy(disk)
    for s in fanned["shapes"]:
        if s["type"] == "disk":
            s.update(type="mesh", **fan())
    rows: dict[str, list] = {"disk": [], "fan": []}
    for sc in (disk, fanned):  # warm-up: the kernels built once
        render_frame(validate_scene(sc), AssetSource(base_dir=FOLDER))
    for seed in (0, 1, 2):
        for name, sc in (("disk", disk), ("fan", fanned)):
            sc = copy.deepcopy(sc)
            sc["integrator"]["seed"] = seed
            t0 = time.perf_counter()
            img, _ = render_frame(validate_scene(sc), AssetSource(base_dir=FOLDER))
            seconds = time.perf_counter() - t0
            ours = img.rgba[..., :3].astype(np.float64)
            ratio, rel = ours.mean(axis=(0, 1)) / ref.mean(axis=(0, 1)), block_errors(ours, ref)
            rows[name].append((ratio, rel.mean(), rel.max(), seconds))
            print(
                f"{name:4s} seed {seed}: means/Mitsuba {np.round(ratio, 4)}  blocks mean {rel.mean():.4f} worst {rel.max():.4f}"
                f"  {seconds:.2f} s",
                flush=True,
            )
    for name, r in rows.items():
        med = np.median([x[0] for x in r], axis=0)
        blocks_mean, blocks_worst, seconds = (np.median([x[k] for x in r]) for k in (1, 2, 3))
        print(f"{name}: medians: means/Mitsuba {np.round(med, 4)}  blocks mean {blocks_mean:.4f} worst {blocks_worst:.4f}  {seconds:.2f} s")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 256)
