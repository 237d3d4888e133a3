"""A Mitsuba 3 scene dictionary from a clfarm scene file, for the subset the bench scenes use.

``to_mitsuba(scene_path)`` reads the clfarm JSON (validated by clfarm first, so the
values are the ones our renderer sees) and returns a dict for ``mi.load_dict``:

* shapes: ``mesh`` files as Mitsuba ``ply`` / ``obj`` shapes (``face_normals``: flat
  shading, as ours without vertex normals), ``rectangle`` as ``rectangle`` (both the
  [-1, 1]^2 square in z = 0), ``sphere``; each shape's world transform becomes its
  ``to_world``; a shape with ``emission`` gets an ``area`` emitter of that radiance;
* materials: ``diffuse`` (reflectance), ``conductor`` (eta, k per RGB channel), ``mirror``
  (Mitsuba's perfect ``conductor``), ``dielectric`` (int_ior); ``two_sided`` as ``twosided``;
* the camera as a ``perspective`` sensor (fov on the film's larger side, as ours), the
  film size, a ``gaussian`` reconstruction filter, ``independent`` sampler, and the path
  integrator with the same max depth and Russian-roulette depth.

Anything else raises `Unsupported` naming the field: the comparison is only made on
scenes both renderers draw the same way.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any


class Unsupported(ValueError):
    pass


def _matrix(shape):
    import numpy as np

    from service.scene.transforms import compose

    return np.asarray(compose(shape.transform), np.float64)


def _bsdf(m, where: str) -> dict:
    t = m.type
    if t == "diffuse":
        if getattr(m, "reflectance_texture", None) is not None or not isinstance(m.reflectance, (list, tuple, float, int)):
            raise Unsupported(f"{where}.reflectance: only constant reflectances convert")
        r = m.reflectance
        b: dict = {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(r) if isinstance(r, (list, tuple)) else [r] * 3}}
    elif t == "conductor":
        b = {
            "type": "conductor",
            "eta": {"type": "rgb", "value": list(m.eta)},
            "k": {"type": "rgb", "value": list(m.k)},
            "specular_reflectance": {"type": "rgb", "value": list(m.tint)},
        }
    elif t == "mirror":
        b = {"type": "conductor", "material": "none", "specular_reflectance": {"type": "rgb", "value": list(m.reflectance)}}
    elif t == "dielectric":
        b = {"type": "dielectric", "int_ior": float(m.ior), "ext_ior": 1.0}
    else:
        raise Unsupported(f"{where}.type: {t!r} has no Mitsuba counterpart here")
    # clfarm's conductor and mirror reflect on both sides unless two_sided is false; Mitsuba's
    # conductor is one-sided (its back face black): unwrapped, a mesh seen from behind (most of the
    # bench terrain) was black in Mitsuba's image and gold in ours
    if getattr(m, "two_sided", False):
        b = {"type": "twosided", "bsdf": b}
    return b


def to_mitsuba(scene_path: str | Path) -> dict:
    import mitsuba as mi

    from service.scene import validate_scene

    path = Path(scene_path)
    scene = validate_scene(path.read_text())
    raw = json.loads(path.read_text())
    materials = {name: _bsdf(m, f"materials.{name}") for name, m in (scene.materials or {}).items()}
    cam = scene.camera
    film = scene.film
    if film.filter.type != "gaussian":
        raise Unsupported(f"film.filter.type: {film.filter.type!r} (the bench converts gaussian)")
    integ = scene.integrator
    if integ.type != "path":
        raise Unsupported(f"integrator.type: {integ.type!r} (the bench converts path)")
    d: dict = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": int(integ.max_depth), "rr_depth": int(integ.rr_depth)},
        "sensor": {
            "type": "perspective",
            "fov": float(cam.fov),
            "fov_axis": "larger",
            "near_clip": float(cam.near),
            "far_clip": float(cam.far),
            "to_world": mi.ScalarTransform4f().look_at(origin=list(cam.eye), target=list(cam.target), up=list(cam.up)),
            "film": {
                "type": "hdrfilm",
                "width": film.width,
                "height": film.height,
                "rfilter": {"type": "gaussian", "stddev": float(film.filter.sigma)},
            },
            "sampler": {"type": "independent", "sample_count": int(scene.integrator.spp)},
        },
    }
    for i, shape in enumerate(scene.shapes):
        where = f"shapes[{i}]"
        m = shape.material
        bsdf = materials[m] if isinstance(m, str) else _bsdf(m, f"{where}.material")
        to_world = mi.ScalarTransform4f(_matrix(shape).tolist())
        if shape.type == "mesh":
            if shape.file is None:
                raise Unsupported(f"{where}: only mesh files convert")
            fmt = shape.format or Path(shape.file).suffix.lstrip(".")
            s: dict = {"type": fmt, "filename": str((path.parent / shape.file).resolve()), "face_normals": True}
        elif shape.type == "rectangle":
            s = {"type": "rectangle"}
        elif shape.type == "sphere":
            s = {"type": "sphere", "center": list(shape.center), "radius": float(shape.radius)}
        else:
            raise Unsupported(f"{where}.type: {shape.type!r} (the bench converts mesh, rectangle, sphere)")
        s["to_world"] = to_world
        s["bsdf"] = bsdf
        emission = getattr(shape, "emission", None)
        if emission is not None:
            s["emitter"] = {"type": "area", "radiance": {"type": "rgb", "value": list(emission)}}
        d[raw["shapes"][i].get("name") or f"shape{i}"] = s
    if scene.lights:
        raise Unsupported("lights: the bench converts emissive shapes only")
    return d


# ---- the end-to-end script: a user's Mitsuba run, as a whole process -----------------------
# bench.pathtrace times `clfarm render SCENE --in-process` as a whole process against this one:
# `python -m bench.mitsuba_scene PLAIN.json VARIANT SPP OUT.exr` imports Mitsuba (nothing of
# clfarm), loads the scene, renders and writes the EXR. PLAIN.json is `plain_dict`'s output,
# written by the bench beforehand: the dict with its transforms as 4x4 lists, so that the
# script pays for no clfarm import or validation.


def plain_dict(scene_path: str | Path) -> dict:
    """`to_mitsuba`'s dict as JSON-able data: each transform as {"matrix": 4x4 rows}."""

    def plain(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if hasattr(v, "matrix") and hasattr(v, "inverse_transpose"):  # a Scalar(Affine)Transform4f
            import numpy as np

            return {"matrix": np.asarray(v.matrix, np.float64).tolist()}
        return v

    return plain(to_mitsuba(scene_path))


def _from_plain(mi, v: Any) -> Any:
    if isinstance(v, dict):
        if set(v) == {"matrix"}:
            return mi.ScalarTransform4f(v["matrix"])
        return {k: _from_plain(mi, x) for k, x in v.items()}
    return v


def main() -> None:
    plain_path, variant, spp, out = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
    t0 = time.perf_counter()
    import mitsuba as mi

    mi.set_variant(variant)
    scene = mi.load_dict(_from_plain(mi, json.loads(Path(plain_path).read_text())))
    t1 = time.perf_counter()
    image = mi.render(scene, spp=spp)
    mi.Bitmap(image).write(out)
    t2 = time.perf_counter()
    print(json.dumps({"import_load": t1 - t0, "render_write": t2 - t1}))


if __name__ == "__main__":
    main()
