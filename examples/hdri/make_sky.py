"""Writes the HDR sky that examples/hdri.json is lit by: ``python examples/hdri/make_sky.py [OUT.exr] [--width W]``.

An equirectangular map in the scene format's convention (service/scene/lights.py:
row 0 the zenith, +Y up, the left edge looking along −Z, u = ¼ along +X) of
linear-RGB radiance (W·sr⁻¹·m⁻²):

* the sky above the horizon: a blue zenith (0.25, 0.45, 0.9) brightening to a white
  horizon (1.1, 1.1, 1.05) as (1 − cos θ)^0.5 (θ from the zenith);
* the ground below it: a grey-brown (0.15, 0.12, 0.1), with a little of the horizon's
  light in the first 5°;
* a sun disk of angular radius ``SUN_RADIUS_DEG`` at elevation ``SUN_ELEVATION_DEG``
  toward azimuth u = ``SUN_U`` (radiance ``SUN_RADIANCE``, warm white), plus a soft
  glow around it.

The committed examples/hdri/sky.exr is this script's output at 256×128 (half
floats, zip): a sky whose sun holds most of the light, the case importance
sampling exists for. Deterministic: the same arguments give the same file.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

SUN_ELEVATION_DEG = 35.0
SUN_U = 0.62
SUN_RADIUS_DEG = 5.0
SUN_RADIANCE = (320.0, 290.0, 250.0)


def sky(width: int = 256, height: int = 128) -> np.ndarray:
    """(height, width, 3) float32 radiance, texel centres at ((i + ½)/W, (j + ½)/H)."""
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    uu, vv = np.meshgrid(u, v)
    theta, phi = np.pi * vv, 2.0 * np.pi * uu
    d = np.stack([np.sin(theta) * np.sin(phi), np.cos(theta), -np.sin(theta) * np.cos(phi)], axis=-1)
    up = np.clip(d[..., 1], 0.0, 1.0)
    t = np.sqrt(1.0 - up)[..., None]
    zenith, horizon = np.array([0.25, 0.45, 0.9]), np.array([1.1, 1.1, 1.05])
    out = zenith * (1.0 - t) + horizon * t
    ground = np.array([0.15, 0.12, 0.1])
    below = d[..., 1] < 0.0
    blend = np.clip(-d[..., 1] / math.sin(math.radians(5.0)), 0.0, 1.0)[..., None]
    out = np.where(below[..., None], horizon * (1.0 - blend) + ground * blend, out)
    el, az = math.radians(SUN_ELEVATION_DEG), 2.0 * math.pi * SUN_U
    sun = np.array([math.cos(el) * math.sin(az), math.sin(el), -math.cos(el) * math.cos(az)])
    cos_to_sun = np.clip(d @ sun, -1.0, 1.0)
    angle = np.degrees(np.arccos(cos_to_sun))
    out = out + np.array([1.0, 0.8, 0.5]) * 3.0 * np.exp(-angle / 6.0)[..., None]  # the glow
    out = np.where((angle <= SUN_RADIUS_DEG)[..., None], np.array(SUN_RADIANCE), out)
    return out.astype(np.float32)


def write_exr(path: str | Path, image: np.ndarray, half: bool = True) -> None:
    import OpenImageIO as oiio

    image = np.ascontiguousarray(image, np.float32)
    spec = oiio.ImageSpec(image.shape[1], image.shape[0], 3, oiio.HALF if half else oiio.FLOAT)
    spec.attribute("compression", "zip")
    out = oiio.ImageOutput.create(str(path))
    if out is None or not out.open(str(path), spec):
        raise OSError(f"cannot write {path}: {oiio.geterror()}")
    out.write_image(image)
    out.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("output", nargs="?", default=str(Path(__file__).with_name("sky.exr")))
    ap.add_argument("--width", type=int, default=256, help="pixels; the height is half of it")
    args = ap.parse_args()
    write_exr(args.output, sky(args.width, args.width // 2))
    print(f"wrote {args.output} ({args.width}×{args.width // 2})")


if __name__ == "__main__":
    main()
