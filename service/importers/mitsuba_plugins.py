"""Mitsuba 3 plugins → clfarm: the one place the mapping lives (one function per plugin kind).

Exact today: ``diffuse`` (one-sided, as Mitsuba's: ``two_sided: false``; inside
``twosided``: true), ``conductor`` (eta/k, ``material`` presets from
`service.scene.conductor_presets`, ``specular_reflectance`` as the tint; no
eta/k/material: a perfect mirror, as Mitsuba's default), ``dielectric``
(ior = int_ior / ext_ior, names like ``bk7`` and ``air`` from Mitsuba's
table), textures ``bitmap`` and ``checkerboard`` (Mitsuba's checkerboard is 2×2
checks of the unit square), emitters ``area``, ``point``, ``constant``, the
filters ``box``, ``tent``, ``gaussian`` (radius 4σ), ``mitchell``,
``catmullrom`` (Mitchell B=0, C=0.5).

Approximated, with a warning naming the element: ``roughconductor`` and
``roughdielectric`` (smooth; roughness dropped), ``thindielectric`` (a solid
dielectric interface), ``plastic`` / ``roughplastic`` (Blinn-Phong: kd the
diffuse reflectance·(1 − F0), ks = F0 of the ior, exponent 1e5 / 2/α² − 2),
``normalmap`` / ``bumpmap`` / ``mask`` (the nested BSDF; the map dropped),
``spot`` (a point light; the cone dropped), ``directional`` (a point light far
away), ``envmap`` (a constant environment of the map's solid-angle mean times ``scale``), ``lanczos``
(Mitchell). Anything else is refused, naming the element and the plugin.
"""

from __future__ import annotations

import numpy as np

from ..scene.conductor_presets import PRESETS
from .errors import ImportRefused
from .mitsuba_objects import Obj

# Mitsuba's named indices of refraction (src/core/... ior table).
IOR = {
    "vacuum": 1.0,
    "helium": 1.000036,
    "hydrogen": 1.000132,
    "air": 1.000277,
    "carbon dioxide": 1.00045,
    "water": 1.333,
    "acetone": 1.36,
    "ethanol": 1.361,
    "carbon tetrachloride": 1.461,
    "glycerol": 1.4729,
    "benzene": 1.501,
    "silicone oil": 1.52045,
    "bromine": 1.661,
    "water ice": 1.31,
    "fused quartz": 1.458,
    "pyrex": 1.47,
    "acrylic glass": 1.49,
    "polypropylene": 1.49,
    "bk7": 1.5046,
    "sodium chloride": 1.544,
    "amber": 1.55,
    "pet": 1.575,
    "diamond": 2.419,
}


class Context:
    """What a mapping needs from the importer: warnings, and turning a texture file into a scene file."""

    def __init__(self, warnings: list[str], add_file):
        self.warnings = warnings
        self.add_file = add_file  # (uri, where) -> the scene's file name

    def warn(self, obj: Obj, text: str) -> None:
        self.warnings.append(f"{obj.type} {obj.label()}: {text}")


def ior(obj: Obj, name: str, default: str) -> float:
    value = obj.get(name, default, ("float", "string", "integer"))
    if isinstance(value, str):
        if value.lower() not in IOR:
            raise ImportRefused(f"{obj.label()}: {name} '{value}' is not a known material (known: {', '.join(sorted(IOR))})")
        return IOR[value.lower()]
    return float(value)


def rgb(obj: Obj, name: str, default: float) -> list[float]:
    value = obj.get(name, None, ("rgb", "spectrum", "float"))
    if value is None:
        tex = obj.child("texture", name)
        if tex is not None:
            raise ImportRefused(f"{tex.label()}: a texture is not supported for '{name}' of {obj.label()}")
        return [default] * 3
    return [float(value)] * 3 if isinstance(value, float) else [float(v) for v in value]


def reflectance(obj: Obj, name: str, default: float, ctx: Context):
    """An RGB triple, or the clfarm texture of a nested ``<texture name=...>``."""
    tex = obj.child("texture", name)
    if tex is not None:
        return texture(tex, ctx)
    return [min(max(v, 0.0), 1.0) for v in rgb(obj, name, default)]


# -- textures --------------------------------------------------------------------------------
def _uv_scale(obj: Obj, ctx: Context) -> list[float]:
    m = obj.get("to_uv", None, ("transform",))
    if m is None:
        return [1.0, 1.0]
    m = np.asarray(m)
    if abs(m[0, 1]) > 1e-9 or abs(m[1, 0]) > 1e-9 or abs(m[0, 3]) > 1e-9 or abs(m[1, 3]) > 1e-9 or m[0, 0] <= 0 or m[1, 1] <= 0:
        ctx.warn(obj, "to_uv: only a positive scale is supported; the rest of the transform dropped")
    return [float(max(abs(m[0, 0]), 1e-6)), float(max(abs(m[1, 1]), 1e-6))]


def texture(obj: Obj, ctx: Context) -> dict:
    if obj.type == "bitmap":
        uri = obj.get("filename", None, ("string",))
        if uri is None:
            raise ImportRefused(f"{obj.label()}: a bitmap needs filename")
        out = {"type": "image", "file": ctx.add_file(uri, obj.label()), "scale": _uv_scale(obj, ctx)}
        out["colorspace"] = "linear" if obj.get("raw", False, ("boolean",)) else "auto"
        out["filter"] = "nearest" if obj.get("filter_type", "bilinear", ("string",)) == "nearest" else "bilinear"
        if obj.get("wrap_mode", "repeat", ("string",)) != "repeat":
            ctx.warn(obj, f"wrap_mode {obj.get('wrap_mode')} rendered as repeat")
        return out
    if obj.type == "checkerboard":
        color0 = [min(max(v, 0.0), 1.0) for v in rgb(obj, "color0", 0.4)]
        color1 = [min(max(v, 0.0), 1.0) for v in rgb(obj, "color1", 0.2)]
        return {"type": "checkerboard", "color0": color0, "color1": color1, "checks": [2, 2], "scale": _uv_scale(obj, ctx)}
    raise ImportRefused(f"{obj.label()}: the texture plugin '{obj.type}' is not supported (bitmap, checkerboard)")


# -- BSDFs -------------------------------------------------------------------------------------
def _conductor(obj: Obj, ctx: Context) -> dict:
    tint = [min(max(v, 0.0), 1.0) for v in rgb(obj, "specular_reflectance", 1.0)]
    preset = obj.get("material", None, ("string",))
    if preset is not None and preset != "none":
        if preset not in PRESETS:
            raise ImportRefused(f"{obj.label()}: material '{preset}' is not a known conductor (e.g. Au, Ag, Cu, Al)")
        eta, k = list(PRESETS[preset][0]), list(PRESETS[preset][1])
    elif "eta" in obj.props or "k" in obj.props:
        eta, k = rgb(obj, "eta", 0.0), rgb(obj, "k", 1.0)
    else:
        return {"type": "mirror", "reflectance": tint}  # Mitsuba's conductor without a material: a perfect mirror
    if min(eta) <= 0.0:
        ctx.warn(obj, f"eta {list(eta)} has a component <= 0; clamped to 1e-4")
    return {"type": "conductor", "eta": [max(float(v), 1e-4) for v in eta], "k": [float(v) for v in k], "tint": tint}


def _dielectric(obj: Obj, ctx: Context) -> dict:
    eta = ior(obj, "int_ior", "bk7") / ior(obj, "ext_ior", "air")
    if eta <= 1.0:
        raise ImportRefused(f"{obj.label()}: int_ior / ext_ior = {eta:g}; clfarm's dielectric needs it > 1")
    refl, trans = rgb(obj, "specular_reflectance", 1.0), rgb(obj, "specular_transmittance", 1.0)
    if refl != trans:
        ctx.warn(obj, "specular_reflectance and specular_transmittance differ; both rendered as specular_transmittance")
    return {"type": "dielectric", "ior": min(eta, 10.0), "tint": [min(max(v, 0.0), 1.0) for v in trans]}


def _plastic(obj: Obj, ctx: Context, exponent: float) -> dict:
    eta = ior(obj, "int_ior", "polypropylene") / ior(obj, "ext_ior", "air")
    f0 = ((eta - 1.0) / (eta + 1.0)) ** 2
    kd = reflectance(obj, "diffuse_reflectance", 0.5, ctx)
    if isinstance(kd, list):
        kd = [v * (1.0 - f0) for v in kd]
    return {"type": "blinn_phong", "kd": kd, "ks": [f0] * 3, "exponent": exponent, "two_sided": False}


def _nested(obj: Obj) -> Obj:
    inner = obj.children_of("bsdf")
    if len(inner) != 1:
        raise ImportRefused(f"{obj.label()}: needs exactly one nested <bsdf> (it has {len(inner)})")
    return inner[0]


def bsdf(obj: Obj, ctx: Context) -> dict:
    """The clfarm material of a Mitsuba BSDF."""
    t = obj.type
    if t == "diffuse":
        return {"type": "diffuse", "reflectance": reflectance(obj, "reflectance", 0.5, ctx), "two_sided": False}
    if t == "twosided":
        inner = obj.children_of("bsdf")
        if len(inner) == 2:
            ctx.warn(obj, "a different BSDF on each side: the front one is used on both")
        if not inner:
            raise ImportRefused(f"{obj.label()}: needs a nested <bsdf>")
        m = bsdf(inner[0], ctx)
        if "two_sided" in m:
            m["two_sided"] = True
        return m
    if t in ("conductor", "roughconductor"):
        if t == "roughconductor":
            ctx.warn(obj, f"rendered as a smooth conductor; roughness (alpha {obj.number('alpha', 0.1):g}) dropped")
        return _conductor(obj, ctx)
    if t in ("dielectric", "roughdielectric", "thindielectric"):
        if t == "roughdielectric":
            ctx.warn(obj, f"rendered as a smooth dielectric; roughness (alpha {obj.number('alpha', 0.1):g}) dropped")
        if t == "thindielectric":
            ctx.warn(obj, "rendered as a solid dielectric interface (a thin sheet's two interfaces are not supported yet)")
        return _dielectric(obj, ctx)
    if t == "plastic":
        ctx.warn(obj, "approximated by a near-specular blinn_phong (exponent 1e5) over the diffuse reflectance")
        return _plastic(obj, ctx, 1.0e5)
    if t == "roughplastic":
        alpha = obj.number("alpha", 0.1)
        exponent = float(min(max(2.0 / max(alpha * alpha, 1e-6) - 2.0, 1.0), 1.0e5))
        ctx.warn(obj, f"approximated by blinn_phong (exponent {exponent:.4g} from alpha {alpha:g})")
        return _plastic(obj, ctx, exponent)
    if t in ("normalmap", "bumpmap", "mask"):
        ctx.warn(obj, f"the {t} dropped; the nested BSDF rendered as is")
        return bsdf(_nested(obj), ctx)
    raise ImportRefused(f"{obj.label()}: the BSDF plugin '{t}' is not supported")


# -- film's reconstruction filter, integrator ----------------------------------------------------
def rfilter(obj: Obj | None, ctx: Context) -> dict:
    if obj is None:
        return {"type": "gaussian", "sigma": 0.5, "radius": 2.0}  # hdrfilm's default: gaussian, stddev 0.5
    t = obj.type
    if t == "box":
        return {"type": "box", "radius": obj.number("radius", 0.5)}
    if t == "tent":
        return {"type": "tent", "radius": obj.number("radius", 1.0)}
    if t == "gaussian":
        sigma = obj.number("stddev", 0.5)
        return {"type": "gaussian", "sigma": sigma, "radius": 4.0 * sigma}  # Mitsuba cuts its Gaussian at 4 sigma
    if t == "mitchell":
        return {"type": "mitchell", "radius": 2.0, "b": obj.number("B", 1.0 / 3.0), "c": obj.number("C", 1.0 / 3.0)}
    if t == "catmullrom":
        return {"type": "mitchell", "radius": 2.0, "b": 0.0, "c": 0.5}
    if t == "lanczos":
        ctx.warn(obj, "rendered with the Mitchell filter (no Lanczos filter yet)")
        return {"type": "mitchell", "radius": 2.0, "b": 1.0 / 3.0, "c": 1.0 / 3.0}
    raise ImportRefused(f"{obj.label()}: the reconstruction filter '{t}' is not supported")


def integrator(obj: Obj | None, ctx: Context, max_depth_limit: int) -> dict:
    if obj is None:
        return {"type": "path", "max_depth": max_depth_limit, "rr_depth": 5}
    t = obj.type
    depth = int(obj.number("max_depth", -1))
    out = {"type": "path", "max_depth": max_depth_limit if depth < 0 else max(depth, 1), "rr_depth": max(int(obj.number("rr_depth", 5)), 1)}
    if obj.get("hide_emitters", False, ("boolean",)):
        ctx.warn(obj, "hide_emitters dropped (emitters are visible)")
    if t == "path":
        return out
    if t == "direct":
        ctx.warn(obj, "rendered with the path tracer at max_depth 2 (direct light)")
        return {"type": "path", "max_depth": 2, "rr_depth": 5}
    ctx.warn(obj, f"the '{t}' integrator is rendered with the path tracer (or choose one with --integrator)")
    return out
