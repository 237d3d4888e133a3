"""How much the Beckmann distribution matters against Mitsuba 3: tests/data/import/mitsuba/beckmann.xml.

``python -m bench.mitsuba_beckmann [--spp N]`` imports the scene (Beckmann, Mitsuba's default
distribution, kept), renders it with clfarm, and again with every microfacet material switched
to GGX of the same alpha (what the importer did before the distribution existed), and prints
each one's channel means relative to Mitsuba's stored reference (beckmann.exr, made by
bench/mitsuba_import_references.py), the 16x16 block errors of tests/image_blocks.py and the
render's time (a loaded machine's: compare the two lines of one run only).
Needs no Mitsuba.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from service.importers import Options, import_path
from service.scene import validate_scene
from tests.image_blocks import block_errors
from tests.test_import_mitsuba_reference import FOLDER, _reference
from worker.assets import AssetSource
from worker.render import render_frame


def render(spp: int, distribution: str | None) -> tuple[np.ndarray, float]:
    """The image and the seconds of its render (the second one: the first builds the program)."""
    result, _ = import_path(FOLDER / "beckmann.xml", options=Options(spp=spp))
    scene = result.scene
    if distribution is not None:
        for m in scene["materials"].values():
            if m.get("type", "").startswith("rough_"):
                m["distribution"] = distribution
        for s in scene["shapes"]:
            m = s.get("material")
            if isinstance(m, dict) and m.get("type", "").startswith("rough_"):
                m["distribution"] = distribution
    valid = validate_scene(scene)
    render_frame(valid, AssetSource(base_dir=FOLDER))
    t0 = time.perf_counter()
    image, _ = render_frame(valid, AssetSource(base_dir=FOLDER))
    return image.rgba[..., :3].astype(np.float64), time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spp", type=int, default=512)
    args = ap.parse_args()
    ref = _reference("beckmann")
    for label, distribution in (("as imported (beckmann)", None), ("forced ggx", "ggx")):
        ours, seconds = render(args.spp, distribution)
        ratio = ours.mean(axis=(0, 1)) / ref.mean(axis=(0, 1))
        rel = block_errors(ours, ref)
        print(
            f"{label:24s} means ours/mitsuba {np.round(ratio, 4).tolist()}  16x16 blocks mean {rel.mean():.4f} "
            f"max {rel.max():.4f}  (render {seconds:.2f} s)"
        )


if __name__ == "__main__":
    main()
