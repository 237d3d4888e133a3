"""Bidirectional path tracing vs the path tracer at equal time: RMSE against a long reference.

``python -m bench.bdpt [--scene caustic|gap] [--width 96] [--bdpt-spp 16] [--reference-spp 1024]``
renders examples/bdpt-caustic.json (a glass sphere casting a caustic from a small sphere
light on a diffuse floor: paths the path tracer finds only when a BSDF sample happens to
hit the small light through the glass) or examples/bdpt-gap.json (a room lit by a small
light hidden above a shelf, through a 10 cm gap along the back wall) at a reduced size with a box filter:

1. the reference: bdpt at ``--reference-spp`` (unbiased, like the path tracer, but
   converged far sooner here; its mean is checked against the path tracer's below);
2. bdpt at ``--bdpt-spp``, timed;
3. the path tracer at the spp that takes the same time (measured rate, one probe run).

Seconds are CPU seconds of the process. Prints the seconds, spp and RMSE (relative to the reference's mean) of both, the RMSE
ratio, and the image means (the path tracer's within noise of the reference's shows that
both converge to the same image). Program builds are paid by warm-up renders first.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def render(d: dict, integ: dict) -> tuple[np.ndarray, float]:
    from service.scene import validate_scene
    from worker.render import render_frame

    scene = validate_scene({**d, "integrator": integ})
    t0 = time.process_time()  # CPU seconds of every thread here: steadier than wall time on a shared machine
    img, _ = render_frame(scene)
    return img.rgba[..., :3].astype(np.float64), time.process_time() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=96)
    ap.add_argument("--bdpt-spp", type=int, default=16)
    ap.add_argument("--reference-spp", type=int, default=1024)
    ap.add_argument("--max-depth", type=int, default=8)
    ap.add_argument("--scene", choices=("caustic", "gap"), default="caustic", help="examples/bdpt-caustic.json or bdpt-gap.json")
    args = ap.parse_args()
    d = json.loads((ROOT / "examples" / f"bdpt-{args.scene}.json").read_text())
    w = args.width
    h = w * d["film"]["height"] // d["film"]["width"]
    d["film"] = {"width": w, "height": h, "tile_size": 32, "filter": {"type": "box"}}
    depth = args.max_depth
    bdpt = {"type": "bdpt", "max_depth": depth, "seed": 1}
    path = {"type": "path", "max_depth": depth, "rr_depth": depth, "seed": 2}
    render(d, {**bdpt, "spp": 1})  # warm-up: program builds
    render(d, {**path, "spp": 1})
    ref, ref_s = render(d, {**bdpt, "spp": args.reference_spp, "seed": 7})
    img_b, secs_b = render(d, {**bdpt, "spp": args.bdpt_spp})
    probe_spp = 4 * args.bdpt_spp
    _, probe_s = render(d, {**path, "spp": probe_spp})
    path_spp = max(1, int(round(probe_spp * secs_b / probe_s)))
    img_p, secs_p = render(d, {**path, "spp": path_spp})
    scale = float(ref.mean())

    def rmse(img: np.ndarray) -> float:
        return float(np.sqrt(((img - ref) ** 2).mean())) / scale

    rb, rp = rmse(img_b), rmse(img_p)
    print(f"scene examples/bdpt-{args.scene}.json at {w}x{h}, max_depth {depth}; reference: bdpt {args.reference_spp} spp ({ref_s:.1f} s)")
    print(f"bdpt  {args.bdpt_spp:5d} spp  {secs_b:6.2f} s  relative RMSE {rb:.4f}")
    print(f"path  {path_spp:5d} spp  {secs_p:6.2f} s  relative RMSE {rp:.4f}")
    print(f"RMSE path / bdpt at equal time: {rp / rb:.2f}x")
    img_pl, long_s = render(d, {**path, "spp": args.reference_spp * 4})
    print(
        f"means: reference {ref.mean():.5f}, bdpt {img_b.mean():.5f}, path {img_p.mean():.5f}, "
        f"path {args.reference_spp * 4} spp {img_pl.mean():.5f} ({long_s:.1f} s)"
    )


if __name__ == "__main__":
    main()
