"""A Mitsuba 3 scene dictionary of examples/materials.json and examples/hdri.json, for timing both renderers.

``to_mitsuba(path)`` validates the clfarm scene and maps it field by field, close enough
that both renderers do the same work per sample (the same shapes, lights, film, filter,
depth and Russian roulette, and each material as Mitsuba's nearest plugin):

* diffuse (constant or checkerboard reflectance; ``two_sided`` as ``twosided``),
  conductor, dielectric, rough_conductor (its index; α, α_u / α_v; a
  ``roughness_texture`` as a bitmap α = r²), rough_dielectric, thin_dielectric,
  rough_plastic (``roughplastic``), plastic (``plastic``; the plastics' diffuse_reflectance
  as diffuse's reflectance), a ``normal_map`` as ``normalmap``, two_sided as
  ``twosided``; gltf_pbr as ``principled`` (base colour, metallic, roughness: not the same
  model, tests/test_materials_numeric.py says how ours is checked);
* spheres, rectangles (their world matrix as ``to_world``), emission as an ``area`` emitter;
* an environment image as ``envmap`` (scale, rotation), a constant one as ``constant``;
* the pinhole camera (fov and its axis), a gaussian or box filter, the path integrator.

The checkerboard's colours may sit on the other squares (Mitsuba's 2 x 2 checks per uv
unit, scaled by ``to_uv``): the same cost, not the same picture. Anything else raises
`Unsupported`, naming the field. Textures are bitmaps flipped upside down (Mitsuba's v = 0
is the image's first row, ours v = 1: bench/mitsuba_map_references.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bench.mitsuba_light_camera_references import environment_emitter, rgb


class Unsupported(ValueError):
    pass


def _bitmap(t, base: Path, where: str, data: bool, square: bool = False) -> dict:
    import mitsuba as mi

    from service.scene.texturefile import load_texture

    if getattr(t, "file", None) is None:
        raise Unsupported(f"{where}: only image files convert")
    fmt = t.format or Path(t.file).suffix.lstrip(".").lower()
    px = load_texture(base / t.file, fmt, "linear" if data and t.colorspace == "auto" else t.colorspace)
    px = np.flipud(px)
    if square:
        r = np.clip(px[..., :1], 0.01, 1.0)
        px = r * r
    filt = "nearest" if t.filter == "nearest" else "bilinear"
    return {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(px, np.float32)), "raw": True, "filter_type": filt}


def _reflectance(r, base: Path, where: str) -> dict:
    import mitsuba as mi

    if isinstance(r, (int, float, list, tuple)):
        return rgb(r)
    if r.type == "checkerboard":
        nu, nv = r.checks
        su, sv = r.scale
        return {
            "type": "checkerboard",
            "color0": rgb(r.color0),
            "color1": rgb(r.color1),
            "to_uv": mi.ScalarTransform4f().scale([nu * su / 2.0, nv * sv / 2.0, 1.0]),
        }
    return _bitmap(r, base, where, data=False)


def _alphas(m, base: Path, where: str) -> dict:
    if m.roughness_texture is not None:
        return {"alpha": _bitmap(m.roughness_texture, base, f"{where}.roughness_texture", data=True, square=True)}
    au, av = m.alphas()
    return {"alpha": au} if au == av else {"alpha_u": au, "alpha_v": av}


def bsdf(m, base: Path, where: str) -> dict:
    """Mitsuba's BSDF of our material m (found at `where`)."""
    t = m.type
    if t == "two_sided":
        return {"type": "twosided", "bsdf": bsdf(m.bsdf, base, f"{where}.bsdf")}
    if t == "diffuse":
        b: dict = {"type": "diffuse", "reflectance": _reflectance(m.reflectance, base, f"{where}.reflectance")}
    elif t == "conductor":
        b = {"type": "conductor", "eta": rgb(m.eta), "k": rgb(m.k), "specular_reflectance": rgb(m.tint)}
    elif t == "dielectric":
        b = {"type": "dielectric", "int_ior": float(m.ior), "ext_ior": 1.0}
    elif t == "rough_conductor":
        if m.base_color is not None:
            raise Unsupported(f"{where}.base_color: Mitsuba has no F82-tint conductor")
        eta, k = m.index()
        b = {"type": "roughconductor", "distribution": m.distribution, "eta": rgb(eta), "k": rgb(k), **_alphas(m, base, where)}
        b["specular_reflectance"] = rgb(m.specular_reflectance)
    elif t == "rough_dielectric":
        b = {"type": "roughdielectric", "distribution": m.distribution, "int_ior": float(m.eta()), "ext_ior": 1.0}
        b.update(_alphas(m, base, where))
    elif t == "thin_dielectric":
        b = {"type": "thindielectric", "int_ior": float(m.eta()), "ext_ior": 1.0}
    elif t == "rough_plastic":
        if m.roughness_texture is not None or m.is_anisotropic():
            raise Unsupported(f"{where}: Mitsuba's roughplastic takes one scalar alpha")
        b = {
            "type": "roughplastic",
            "distribution": m.distribution,
            "alpha": m.alphas()[0],
            "int_ior": float(m.eta()),
            "ext_ior": 1.0,
            "diffuse_reflectance": _reflectance(m.diffuse_reflectance, base, f"{where}.diffuse_reflectance"),
            "specular_reflectance": rgb(m.specular_reflectance),
            "nonlinear": bool(m.nonlinear),
        }
    elif t == "plastic":
        b = {
            "type": "plastic",
            "int_ior": float(m.eta()),
            "ext_ior": 1.0,
            "diffuse_reflectance": _reflectance(m.diffuse_reflectance, base, f"{where}.diffuse_reflectance"),
            "specular_reflectance": rgb(m.specular_reflectance),
            "nonlinear": bool(m.nonlinear),
        }
    elif t == "gltf_pbr":
        if m.base_color_texture is not None or m.metallic_roughness_texture is not None:
            raise Unsupported(f"{where}: gltf_pbr textures do not convert")
        b = {"type": "principled", "base_color": rgb(m.base_color), "metallic": float(m.metallic), "roughness": float(m.roughness)}
    else:
        raise Unsupported(f"{where}.type: {t!r} is not mapped")
    if getattr(m, "opacity", None) is not None:
        raise Unsupported(f"{where}.opacity: not mapped here")
    if getattr(m, "normal_map", None) is not None:
        b = {"type": "normalmap", "normalmap": _bitmap(m.normal_map, base, f"{where}.normal_map", data=True), "bsdf": b}
    # conductor: clfarm's reflects on both sides unless two_sided is false; Mitsuba's is one-sided
    if t in ("diffuse", "conductor") and getattr(m, "two_sided", False):
        b = {"type": "twosided", "bsdf": b}
    return b


def to_mitsuba(path: str | Path) -> dict:
    """Mitsuba's scene of the clfarm scene file at `path`."""
    path = Path(path)
    return scene_to_mitsuba(json.loads(path.read_text()), path.resolve().parent)


def scene_to_mitsuba(d: dict, base: Path) -> dict:
    """Mitsuba's scene of the clfarm scene document d, whose files are relative to `base`."""
    import mitsuba as mi

    from service.scene import validate_scene

    sc = validate_scene(d)
    cam, film, integ = sc.camera, sc.film, sc.integrator
    if cam.type != "perspective":
        raise Unsupported(f"camera.type: {cam.type!r} (the pinhole converts)")
    if integ.type != "path":
        raise Unsupported(f"integrator.type: {integ.type!r} (the path tracer converts)")
    T = mi.ScalarTransform4f
    rfilter = {"type": "gaussian", "stddev": float(film.filter.sigma)} if film.filter.type == "gaussian" else {"type": "box"}
    out: dict = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": int(integ.max_depth), "rr_depth": int(integ.rr_depth)},
        "sensor": {
            "type": "perspective",
            "fov": float(cam.fov),
            "fov_axis": cam.fov_axis,
            "near_clip": 1e-3,
            "to_world": T().look_at(origin=list(cam.eye), target=list(cam.target), up=list(cam.up)),
            "film": {"type": "hdrfilm", "width": film.width, "height": film.height, "rfilter": rfilter, "pixel_format": "rgb"},
            "sampler": {"type": "independent", "sample_count": int(integ.spp)},
        },
    }
    for i, s in enumerate(sc.shapes):
        where = f"shapes[{i}]"
        b = bsdf(sc.material_of(i), base, f"{where}.material")
        if s.type == "sphere":
            c, r = s.world_center_radius()
            shape: dict = {"type": "sphere", "center": [float(x) for x in c], "radius": float(r)}
        elif s.type == "rectangle":
            shape = {"type": "rectangle", "to_world": T(s.matrix().tolist())}
        else:
            raise Unsupported(f"{where}.type: {s.type!r} (spheres and rectangles convert)")
        shape["bsdf"] = b
        if s.emission is not None:
            if s.emission_texture is not None:
                raise Unsupported(f"{where}.emission_texture: not mapped here")
            shape["emitter"] = {"type": "area", "radiance": rgb(s.emission)}
        out[f"shape{i}"] = shape
    for i, light in enumerate(sc.lights):
        if light.type != "environment":
            raise Unsupported(f"lights[{i}].type: {light.type!r} (environments convert)")
        out[f"light{i}"] = environment_emitter(light, base)
    return out
