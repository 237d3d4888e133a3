"""Render the microfacet materials' reference images with Mitsuba 3 (an independent renderer).

``python -m bench.mitsuba_material_references --spp 4096`` wrote tests/data/materials/:
for each case of `CASES`, NAME.exr (Mitsuba 3.9.1, variant scalar_rgb) and
NAME.json, the same scene as a clfarm scene document, which
tests/test_materials_mitsuba.py renders in process and compares with the EXR.

The scene (`scene`): a sphere of the material under test (radius 0.8 at the
origin) on a one-sided diffuse floor (reflectance 0.5, y = -0.8), lit by a
one-sided square area light above it (radiance 10, facing down) and a constant
environment (radiance 0.5); a pinhole camera of 40 degrees, 64 x 64 pixels, a box
filter of one pixel, path tracing to max depth 12 (Russian roulette from depth 5,
Mitsuba's rule, which clfarm's path tracer also uses). Each material is given to
both renderers in its own words (`CASES`: our contract's fields, Mitsuba's
plugin and parameters), with the exterior index 1 on both sides (Mitsuba's default
exterior is air, 1.000277: it is set to 1 here).

The texture-driven features (maps, anisotropy, textured emission, two_sided) have
references of their own: bench/mitsuba_map_references.py.

Needs the ``bench`` extra (mitsuba).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent.parent / "tests" / "data" / "materials"
SIZE = 64
MAX_DEPTH = 12
OUR_SPP = 1024  # what the test renders ours at (a few seconds each)
EYE, TARGET, UP, FOV = (0.0, 1.2, 4.2), (0.0, -0.1, 0.0), (0.0, 1.0, 0.0), 40.0
ENV_RADIANCE = 0.5
LIGHT_RADIANCE = 10.0
# the square [-1, 1]^2 (z = 0, normal +z) placed as the floor (normal +y) and as the light (normal -y)
FLOOR = [[4.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, -0.8], [0.0, -4.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
LIGHT = [[0.5, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 2.5], [0.0, 0.5, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]

# name -> (our material, Mitsuba's bsdf)
CASES: dict[str, tuple[dict, dict]] = {
    "rough_conductor_au": (
        {"type": "rough_conductor", "material": "Au", "alpha": 0.2},
        {"type": "roughconductor", "material": "Au", "distribution": "ggx", "alpha": 0.2},
    ),
    "rough_conductor_cu": (
        # by perceptual roughness: alpha = 0.6^2. Isotropic, as every case: the anisotropy axes follow
        # the shading frame's tangent (onb_from_normal), not Mitsuba's dp/du of a sphere
        {"type": "rough_conductor", "material": "Cu", "roughness": 0.6},
        {"type": "roughconductor", "material": "Cu", "distribution": "ggx", "alpha": 0.36},
    ),
    "rough_dielectric": (
        {"type": "rough_dielectric", "int_ior": 1.5, "ext_ior": 1.0, "alpha": 0.15},
        {"type": "roughdielectric", "int_ior": 1.5, "ext_ior": 1.0, "distribution": "ggx", "alpha": 0.15},
    ),
    "thin_dielectric": (
        {"type": "thin_dielectric", "ior": 1.5},
        {"type": "thindielectric", "int_ior": 1.5, "ext_ior": 1.0},
    ),
}


def scene(material: dict, spp: int) -> dict:
    """The clfarm scene document of a case."""
    return {
        "name": "materials-reference",
        "camera": {"eye": list(EYE), "target": list(TARGET), "up": list(UP), "fov": FOV},
        "film": {"width": SIZE, "height": SIZE, "tile_size": 32, "filter": {"type": "box", "radius": 0.5}},
        "integrator": {"type": "path", "spp": spp, "max_depth": MAX_DEPTH, "rr_depth": 5, "seed": 0},
        "shapes": [
            {"name": "ball", "type": "sphere", "center": [0.0, 0.0, 0.0], "radius": 0.8, "material": material},
            {"name": "floor", "type": "rectangle", "material": {"type": "diffuse", "two_sided": False}, "transform": [{"matrix": FLOOR}]},
            {
                "name": "light",
                "type": "rectangle",
                "material": {"type": "diffuse", "two_sided": False},
                "transform": [{"matrix": LIGHT}],
                "emission": [LIGHT_RADIANCE] * 3,
            },
        ],
        "lights": [{"type": "environment", "radiance": ENV_RADIANCE}],
    }


def mitsuba_scene(bsdf: dict, spp: int) -> dict:
    import mitsuba as mi

    T = mi.ScalarTransform4f
    grey = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.5, 0.5, 0.5]}}
    return {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": MAX_DEPTH, "rr_depth": 5},
        "sensor": {
            "type": "perspective",
            "fov": FOV,
            "to_world": T().look_at(origin=list(EYE), target=list(TARGET), up=list(UP)),
            "sampler": {"type": "independent", "sample_count": spp},
            "film": {"type": "hdrfilm", "width": SIZE, "height": SIZE, "rfilter": {"type": "box"}, "pixel_format": "rgb"},
        },
        "ball": {"type": "sphere", "center": [0.0, 0.0, 0.0], "radius": 0.8, "bsdf": bsdf},
        "floor": {"type": "rectangle", "to_world": T(FLOOR), "bsdf": grey},
        "light": {
            "type": "rectangle",
            "to_world": T(LIGHT),
            "bsdf": grey,
            "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [LIGHT_RADIANCE] * 3}},
        },
        "env": {"type": "constant", "radiance": {"type": "rgb", "value": [ENV_RADIANCE] * 3}},
    }


def render(name: str, spp: int, variant: str = "scalar_rgb"):
    import mitsuba as mi
    import numpy as np

    mi.set_variant(variant)
    scene_ = mi.load_dict(mitsuba_scene(CASES[name][1], spp))
    t0 = time.perf_counter()
    image = mi.render(scene_, spp=spp)  # seed 0
    return np.array(image, dtype=np.float32), time.perf_counter() - t0


def write_exr(path: Path, img, note: str) -> None:
    """A float EXR of an (h, w, channels) image (zip-compressed), `note` in its header."""
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(img.shape[1], img.shape[0], img.shape[2], oiio.FLOAT)
    spec.attribute("compression", "zip")
    spec.attribute("clfarm:reference", note)
    out = oiio.ImageOutput.create(str(path))
    assert out is not None, "OpenImageIO has no EXR writer"
    out.open(str(path), spec)
    out.write_image(img)
    out.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spp", type=int, default=2048)
    ap.add_argument("--variant", default="scalar_rgb")
    ap.add_argument("--only", nargs="*", default=None, help="case names (default: all)")
    ap.add_argument("-o", "--output", type=Path, default=OUT)
    args = ap.parse_args()
    args.output.mkdir(parents=True, exist_ok=True)
    for name in args.only or CASES:
        img, seconds = render(name, args.spp, args.variant)
        write_exr(args.output / f"{name}.exr", img, f"mitsuba {args.variant} {name} spp={args.spp}")
        (args.output / f"{name}.json").write_text(json.dumps(scene(CASES[name][0], OUR_SPP), indent=1) + "\n")
        print(f"{name}: {args.spp} spp in {seconds:.1f} s, means {img.reshape(-1, 3).mean(axis=0).round(4).tolist()}")


if __name__ == "__main__":
    main()
