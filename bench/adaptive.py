"""Samples adaptive sampling saves at equal error, on the Cornell box (examples/cornell-box.json).

    python -m bench.adaptive [--size 64] [--threshold 0.05] [--reference-spp 4096]

Renders (in this process, real kernels) a high-spp reference of another seed,
the adaptive render, and uniform renders of 2^k spp; the error of each is
the RMS over the image of the relative luminance error against the reference
(relative to max(luminance, 0.01), the adaptive estimate's own metric). The
uniform spp of equal error is interpolated log-log between the two uniform
renders around the adaptive one's error; the saving is 1 - adaptive samples
/ uniform samples at that spp.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from service.scene import validate_scene
from worker.adaptive_sampling import RELATIVE_FLOOR
from worker.assets import AssetSource
from worker.render import render_frame

LUMA = np.array([0.2126, 0.7152, 0.0722])
CORNELL = Path(__file__).resolve().parents[1] / "examples" / "cornell-box.json"


def scene(size: int, spp: int, seed: int, threshold: float | None = None, min_spp: int = 16) -> dict:
    d = json.loads(CORNELL.read_text())
    d["film"].update(width=size, height=size, tile_size=min(32, size))
    d["integrator"].update(spp=spp, seed=seed)
    if threshold is not None:
        d["integrator"].update(noise_threshold=threshold, min_spp=min_spp)
    return d


def render(d: dict):
    """(image, seconds) of the scene rendered in this process."""
    return render_frame(validate_scene(d), AssetSource(base_dir=CORNELL.parent))


def rel_error(image, reference) -> float:
    """RMS over the image of the relative luminance error."""
    y, ref = image.rgba[..., :3] @ LUMA, reference.rgba[..., :3] @ LUMA
    return float(np.sqrt(np.mean(((y - ref) / np.maximum(ref, RELATIVE_FLOOR)) ** 2)))


def worst_block(image, reference, block: int = 8) -> float:
    """The largest over 8x8 blocks of their RMS relative luminance error (what the threshold bounds)."""
    y, ref = image.rgba[..., :3] @ LUMA, reference.rgba[..., :3] @ LUMA
    rel = ((y - ref) / np.maximum(ref, RELATIVE_FLOOR)) ** 2
    h, w = rel.shape
    rel = rel[: h // block * block, : w // block * block].reshape(h // block, block, w // block, block)
    return float(np.sqrt(rel.mean(axis=(1, 3))).max())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--threshold", type=float, default=0.05)
    ap.add_argument("--max-spp", type=int, default=1024)
    ap.add_argument("--reference-spp", type=int, default=4096)
    a = ap.parse_args()
    t0 = time.perf_counter()
    reference, _ = render(scene(a.size, a.reference_spp, seed=12345))
    adaptive, ad_seconds = render(scene(a.size, a.max_spp, seed=1, threshold=a.threshold))
    ad_error, ad_spp, ad_worst = rel_error(adaptive, reference), float(adaptive.spp.mean()), worst_block(adaptive, reference)
    print(f"Cornell box {a.size}x{a.size}, reference {a.reference_spp} spp ({time.perf_counter() - t0:.1f} s)")
    print(
        f"adaptive  threshold {a.threshold}: mean {ad_spp:.1f} spp (min {adaptive.spp.min():.0f}, max {adaptive.spp.max():.0f}),"
        f" error {ad_error:.4f}, worst block {ad_worst:.4f}, {ad_seconds:.2f} s"
    )
    uniform: list[tuple[int, float, float]] = []
    spp = 16
    while spp <= a.max_spp:
        image, seconds = render(scene(a.size, spp, seed=1))
        uniform.append((spp, rel_error(image, reference), worst_block(image, reference)))
        print(f"uniform   {spp:5d} spp: error {uniform[-1][1]:.4f}, worst block {uniform[-1][2]:.4f}, {seconds:.2f} s")
        if uniform[-1][1] < ad_error and uniform[-1][2] < ad_worst:
            break
        spp *= 2
    for name, k, target in (("RMS error", 1, ad_error), ("worst-block error", 2, ad_worst)):
        below = [i for i, u in enumerate(uniform) if u[k] < target]
        if not below or below[0] == 0:
            print(f"{name}: the uniform renders did not bracket the adaptive one's; change --max-spp or --threshold")
            continue
        (s0, *e0), (s1, *e1) = uniform[below[0] - 1], uniform[below[0]]
        slope = (math.log(e1[k - 1]) - math.log(e0[k - 1])) / (math.log(s1) - math.log(s0))  # error ~ spp^slope
        equal = s0 * math.exp((math.log(target) - math.log(e0[k - 1])) / slope)
        print(f"equal {name}: uniform {equal:.1f} spp; adaptive takes {ad_spp / equal:.2f} of its samples (saves {1 - ad_spp / equal:.0%})")


if __name__ == "__main__":
    main()
