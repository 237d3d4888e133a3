"""Render the texture-driven materials' reference images with Mitsuba 3 (an independent renderer).

``python -m bench.mitsuba_map_references [--spp 4096] [--only NAME ...]`` writes
tests/data/materials/maps/: the small textures of `textures` (float EXR, linear),
and for each case of `CASES` NAME.json (the scene as a clfarm document, which
tests/test_maps_mitsuba.py renders in process at `OUR_SPP`) and NAME-mitsuba.exr
(Mitsuba's render of the same scene, variant scalar_rgb).

The scene (`scene`): a plane (the square of half-size 1.5 in y = 0, normal +y,
uv (0, 0) at (-1.5, 0, 1.5), +u along +x, +v along -z) seen from 45 degrees
above by a pinhole camera of 40 degrees, 64 x 64 pixels, a box filter of one
pixel, path tracing to depth 12 (Russian roulette from depth 5), lit by a
one-sided square light (radiance 10) where the camera's mirror image of the
plane's centre is, and a constant environment (radiance 0.5). The cases put the
feature on the plane (or, for the mask and the textured emitter, on a card above
or behind it):

* ``roughness_texture``: rough_conductor Au whose roughness is a texture; Mitsuba's
  ``roughconductor`` with a bitmap ``alpha`` of the same texels squared (α = r²;
  nearest filtering on both sides, so squaring commutes with the lookup);
* ``reflectance_texture``: a diffuse plane whose reflectance is an RGB image
  (bilinear: texel centres at (i + 0.5)/n on both sides; the footprint is below a
  texel, so our mipmap stays at level 0); Mitsuba's ``diffuse`` with a bitmap;
* ``normal_map``: a diffuse plane with a tangent-space normal map of gentle ridges
  (tilts below 13 degrees: the camera's rays meet the plane at 29 degrees or more,
  so no mirror direction leaves below it and our valid-reflection bend, which
  Mitsuba has not, never acts), lit by the square light alone (radiance 40); Mitsuba's
  ``normalmap`` BSDF (its frame: s = ∂p/∂u, t = n × s, the rectangle's +u / +v as
  ours). Not under the environment: there Mitsuba 3.9.1's normalmap is too dark. A
  plane of one constant 20-degree tilt under a uniform sky of radiance L has the
  closed form ρ L (1 + cos θ) / 2 (the sky's view factor of a tilted plane); ours
  gives it to 0.01 %, Mitsuba 2.8 % less (0.5655 for 0.5819, path and direct
  integrators alike, no other shape in the scene), and in this scene with the
  environment ours was 0.4 % brighter than Mitsuba, 1.3 % with 25-degree tilts.
  tests/test_maps_mitsuba.py checks ours against the closed form instead;
* ``opacity``: a diffuse card with a striped cut-out mask above a diffuse floor,
  between it and the light (the mask shows in the card and in its shadow);
  Mitsuba's ``mask`` BSDF with the 0/1 opacity, rendered by ``volpath``, whose
  shadow rays pass null surfaces as ours do;
* ``anisotropic``: rough_conductor Cu with alpha_u = 0.05, alpha_v = 0.35 (along the
  plane's u and v); Mitsuba's ``roughconductor`` with the same alpha_u / alpha_v;
* ``emission_texture``: a card of textured emission behind the plane's centre,
  facing the camera, lighting a diffuse plane; Mitsuba's ``area`` emitter with a
  bitmap radiance (texels × the emission);
* ``two_sided``: the plane turned over (its front faces down) of a two_sided
  rough_conductor Au; Mitsuba's ``twosided`` of ``roughconductor``.

Mitsuba looks bitmaps up with v = 0 at the image's first row, ours with v = 1 there
(OBJ's convention, docs/scene-format.md): Mitsuba gets each texture flipped
upside down, so the same texel lands on the same point. Needs the ``bench`` extra.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path

import numpy as np

from bench.mitsuba_material_references import write_exr

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "tests" / "data" / "materials" / "maps"
SIZE = 64
MAX_DEPTH = 12
OUR_SPP = 256  # what the test renders ours at (about two seconds each)
EYE, TARGET, UP, FOV = (0.0, 2.6, 2.6), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 40.0
ENV_RADIANCE = 0.5
LIGHT_RADIANCE = 10.0
_S = 0.5**0.5
# the square [-1, 1]^2 (z = 0, normal +z) placed as the plane (normal +y, u along +x, v along -z), the
# light (half-size 0.35 at (0, 2, -2), facing the plane's centre) and the cards
PLANE = [[1.5, 0.0, 0.0, 0.0], [0.0, 0.0, 1.5, 0.0], [0.0, -1.5, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
PLANE_UNDERSIDE = [[1.5, 0.0, 0.0, 0.0], [0.0, 0.0, -1.5, 0.0], [0.0, 1.5, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
LIGHT = [[0.35, 0.0, 0.0, 0.0], [0.0, 0.35 * _S, -_S, 2.0], [0.0, 0.35 * _S, _S, -2.0], [0.0, 0.0, 0.0, 1.0]]
MASK_CARD = [[0.7, 0.0, 0.0, 0.0], [0.0, 0.0, 0.7, 0.6], [0.0, -0.7, 0.0, 0.2], [0.0, 0.0, 0.0, 1.0]]
EMITTER_CARD = [[0.8, 0.0, 0.0, 0.0], [0.0, 0.4 * _S, _S, 0.45], [0.0, -0.4 * _S, _S, -1.0], [0.0, 0.0, 0.0, 1.0]]
EMISSION = 4.0


def textures() -> dict[str, np.ndarray]:
    """The test textures, (rows, columns, channels) float32, row 0 the top of the picture (v = 1)."""
    j, i = np.meshgrid(np.arange(8), np.arange(8))  # i: row, j: column
    rough = np.where((i // 2 + j // 2) % 2 == 0, 0.25, 0.6) + 0.02 * j
    albedo = np.random.default_rng(11).uniform(0.1, 0.9, (8, 8, 3))
    n = 16
    u = (np.arange(n) + 0.5) / n
    uu, vv = np.meshgrid(u, 1.0 - u)  # v of each texel's centre: row 0 is v = 1
    tilt = np.stack([0.2 * np.sin(2 * np.pi * 2 * uu), 0.1 * np.cos(2 * np.pi * vv), np.ones_like(uu)], axis=-1)
    normal = 0.5 * (tilt / np.linalg.norm(tilt, axis=-1, keepdims=True) + 1.0)
    mask = np.where((j // 2) % 2 == 0, 1.0, 0.0)
    mask[2:4, :] = 1.0  # a bar across the stripes: the mask is not symmetric under a flip of v
    emit = np.random.default_rng(12).uniform(0.2, 1.0, (4, 4, 3))
    out = {"rough": rough[..., None], "albedo": albedo, "normal": normal, "mask": mask[..., None], "emit": emit}
    return {k: np.ascontiguousarray(v, np.float32) for k, v in out.items()}


def _ours_tex(name: str, filter_: str) -> dict:
    return {"type": "image", "file": f"{name}.exr", "filter": filter_}


def _mi_tex(name: str, filter_: str, scale: float = 1.0) -> dict:
    import mitsuba as mi

    data = np.ascontiguousarray(np.flipud(textures()[name]) * np.float32(scale))
    return {"type": "bitmap", "bitmap": mi.Bitmap(data), "filter_type": filter_, "raw": True, "wrap_mode": "repeat"}


_GREY = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.5, 0.5, 0.5]}}

# name -> what differs from the base scene: our plane material, Mitsuba's bsdf, and optional extras
CASES: dict[str, dict] = {
    "roughness_texture": {
        "ours": {"type": "rough_conductor", "material": "Au", "roughness_texture": _ours_tex("rough", "nearest")},
        "mitsuba": lambda: {
            "type": "roughconductor",
            "material": "Au",
            "distribution": "ggx",
            "alpha": {**_mi_tex("rough", "nearest"), "bitmap": _squared("rough")},
        },
    },
    "reflectance_texture": {
        "ours": {"type": "diffuse", "two_sided": False, "reflectance": _ours_tex("albedo", "bilinear")},
        "mitsuba": lambda: {"type": "diffuse", "reflectance": _mi_tex("albedo", "bilinear")},
    },
    "normal_map": {
        "ours": {"type": "diffuse", "two_sided": False, "reflectance": [0.6, 0.6, 0.6], "normal_map": _ours_tex("normal", "bilinear")},
        "mitsuba": lambda: {
            "type": "normalmap",
            "normalmap": _mi_tex("normal", "bilinear"),
            "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.6, 0.6, 0.6]}},
        },
        "env": 0.0,  # the area light alone: Mitsuba's normalmap under an environment is too dark (module doc)
        "light": 40.0,  # brighter, so the shading of the ridges is well above the errors' softening of 0.05
    },
    "opacity": {
        "ours": {"type": "diffuse", "two_sided": False},
        "mitsuba": lambda: _GREY,
        "card": {
            "matrix": MASK_CARD,
            "ours": {"type": "diffuse", "two_sided": False, "reflectance": [0.8, 0.3, 0.2], "opacity": _ours_tex("mask", "nearest")},
            "mitsuba": lambda: {
                "type": "mask",
                "opacity": _mi_tex("mask", "nearest"),
                "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.8, 0.3, 0.2]}},
            },
        },
        "integrator": "volpath",
    },
    "anisotropic": {
        "ours": {"type": "rough_conductor", "material": "Cu", "alpha_u": 0.05, "alpha_v": 0.35},
        "mitsuba": lambda: {"type": "roughconductor", "material": "Cu", "distribution": "ggx", "alpha_u": 0.05, "alpha_v": 0.35},
    },
    "emission_texture": {
        "ours": {"type": "diffuse", "two_sided": False},
        "mitsuba": lambda: _GREY,
        "card": {
            "matrix": EMITTER_CARD,
            "ours": {"type": "diffuse", "two_sided": False},
            "mitsuba": lambda: _GREY,
            "emission_texture": "emit",
        },
    },
    "two_sided": {
        "ours": {"type": "two_sided", "bsdf": {"type": "rough_conductor", "material": "Au", "alpha": 0.25}},
        "mitsuba": lambda: {"type": "twosided", "bsdf": {"type": "roughconductor", "material": "Au", "distribution": "ggx", "alpha": 0.25}},
        "plane": PLANE_UNDERSIDE,
    },
}


def _squared(name: str):
    """The bitmap of a roughness texture's α = r² (Mitsuba's alpha), flipped as `_mi_tex`'s."""
    import mitsuba as mi

    r = np.clip(np.flipud(textures()[name]), 0.01, 1.0)
    return mi.Bitmap(np.ascontiguousarray(r * r, np.float32))


def scene(name: str, spp: int = OUR_SPP) -> dict:
    """The clfarm scene document of a case."""
    case = CASES[name]
    shapes = [
        {
            "name": "plane",
            "type": "rectangle",
            "material": copy.deepcopy(case["ours"]),
            "transform": [{"matrix": case.get("plane", PLANE)}],
        },
        {
            "name": "light",
            "type": "rectangle",
            "material": {"type": "diffuse", "two_sided": False},
            "transform": [{"matrix": LIGHT}],
            "emission": [case.get("light", LIGHT_RADIANCE)] * 3,
        },
    ]
    card = case.get("card")
    if card is not None:
        shape = {"name": "card", "type": "rectangle", "material": copy.deepcopy(card["ours"]), "transform": [{"matrix": card["matrix"]}]}
        if "emission_texture" in card:
            shape.update(emission=[EMISSION] * 3, emission_texture=_ours_tex(card["emission_texture"], "nearest"))
        shapes.append(shape)
    return {
        "name": f"maps-{name}",
        "camera": {"eye": list(EYE), "target": list(TARGET), "up": list(UP), "fov": FOV},
        "film": {"width": SIZE, "height": SIZE, "tile_size": 32, "filter": {"type": "box", "radius": 0.5}},
        "integrator": {"type": "path", "spp": spp, "max_depth": MAX_DEPTH, "rr_depth": 5, "seed": 0},
        "shapes": shapes,
        "lights": [{"type": "environment", "radiance": env}] if (env := case.get("env", ENV_RADIANCE)) > 0.0 else [],
    }


def mitsuba_scene(name: str, spp: int) -> dict:
    import mitsuba as mi

    T = mi.ScalarTransform4f
    case = CASES[name]
    d = {
        "type": "scene",
        "integrator": {"type": case.get("integrator", "path"), "max_depth": MAX_DEPTH, "rr_depth": 5},
        "sensor": {
            "type": "perspective",
            "fov": FOV,
            "to_world": T().look_at(origin=list(EYE), target=list(TARGET), up=list(UP)),
            "sampler": {"type": "independent", "sample_count": spp},
            "film": {"type": "hdrfilm", "width": SIZE, "height": SIZE, "rfilter": {"type": "box"}, "pixel_format": "rgb"},
        },
        "plane": {"type": "rectangle", "to_world": T(case.get("plane", PLANE)), "bsdf": case["mitsuba"]()},
        "light": {
            "type": "rectangle",
            "to_world": T(LIGHT),
            "bsdf": _GREY,
            "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [case.get("light", LIGHT_RADIANCE)] * 3}},
        },
    }
    if (env := case.get("env", ENV_RADIANCE)) > 0.0:
        d["env"] = {"type": "constant", "radiance": {"type": "rgb", "value": [env] * 3}}
    card = case.get("card")
    if card is not None:
        d["card"] = {"type": "rectangle", "to_world": T(card["matrix"]), "bsdf": card["mitsuba"]()}
        if "emission_texture" in card:
            d["card"]["emitter"] = {"type": "area", "radiance": _mi_tex(card["emission_texture"], "nearest", EMISSION)}
    return d


def render(name: str, spp: int, variant: str = "scalar_rgb") -> tuple[np.ndarray, float]:
    import mitsuba as mi

    mi.set_variant(variant)
    scene_ = mi.load_dict(mitsuba_scene(name, spp))
    t0 = time.perf_counter()
    image = np.array(mi.render(scene_, spp=spp, seed=0), dtype=np.float32)[..., :3]
    return np.ascontiguousarray(image), time.perf_counter() - t0


def write_textures(out: Path) -> None:
    for name, data in textures().items():
        write_exr(out / f"{name}.exr", data, f"clfarm test texture {name}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spp", type=int, default=4096)
    ap.add_argument("--variant", default="scalar_rgb")
    ap.add_argument("--only", nargs="*", default=None, help="case names (default: all)")
    ap.add_argument("-o", "--output", type=Path, default=OUT)
    args = ap.parse_args()
    args.output.mkdir(parents=True, exist_ok=True)
    write_textures(args.output)
    for name in args.only or CASES:
        img, seconds = render(name, args.spp, args.variant)
        write_exr(args.output / f"{name}-mitsuba.exr", img, f"mitsuba {args.variant} {name} spp={args.spp}")
        (args.output / f"{name}.json").write_text(json.dumps(scene(name), indent=1) + "\n")
        print(f"{name}: {args.spp} spp in {seconds:.1f} s, means {img.reshape(-1, 3).mean(axis=0).round(4).tolist()}", flush=True)


if __name__ == "__main__":
    main()
