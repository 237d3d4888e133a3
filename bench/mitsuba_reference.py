"""Render the Cornell box reference image with Mitsuba 3 (an independent renderer).

``python -m bench.mitsuba_reference --spp 4096 -o tests/data/cornell-mitsuba.exr``
wrote the reference that tests/test_cornell_reference.py compares against:
``mi.cornell_box()``, the scene ../shared/reference/cornell-box.json describes,
variant scalar_rgb, max depth 8, Gaussian filter σ = 0.5 px, 256×256.
Needs the ``bench`` extra (``pip install -e '.[bench]'``).
"""

from __future__ import annotations

import argparse
import time


def render(spp: int, variant: str = "scalar_rgb", seed: int = 0):
    import mitsuba as mi

    mi.set_variant(variant)
    scene_dict = mi.cornell_box()
    scene_dict["sensor"]["sampler"]["sample_count"] = spp
    scene = mi.load_dict(scene_dict)
    t0 = time.perf_counter()
    image = mi.render(scene, spp=spp, seed=seed)
    import numpy as np

    img = np.array(image, dtype=np.float32)
    return img, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spp", type=int, default=4096)
    ap.add_argument("--variant", default="scalar_rgb")
    ap.add_argument("-o", "--output", default="tests/data/cornell-mitsuba.exr")
    args = ap.parse_args()
    img, seconds = render(args.spp, args.variant)
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(img.shape[1], img.shape[0], 3, oiio.HALF)
    spec.attribute("compression", "zip")
    spec.attribute("clfarm:reference", f"mitsuba {args.variant} mi.cornell_box() spp={args.spp}")
    out = oiio.ImageOutput.create(args.output)
    out.open(args.output, spec)
    out.write_image(img)
    out.close()
    print(f"{args.output}: {args.spp} spp in {seconds:.1f} s")


if __name__ == "__main__":
    main()
