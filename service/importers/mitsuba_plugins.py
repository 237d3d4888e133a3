"""Mitsuba 3 plugins → clfarm: the one place the mapping lives (one function per plugin kind).

Exact: ``diffuse`` (one-sided, as Mitsuba's: ``two_sided: false``; inside
``twosided``: true), ``conductor`` and ``roughconductor`` (eta/k, ``material``
presets from `service.scene.conductor_presets`, ``specular_reflectance``; no
material: F = 1), ``dielectric``, ``roughdielectric`` and ``thindielectric``
(int_ior / ext_ior, names like ``bk7`` and ``air`` from Mitsuba's table),
``plastic`` (→ ``plastic``, a textured diffuse_reflectance too), ``twosided``
(the flag, or the ``two_sided`` wrapper of rough_conductor / rough_plastic /
plastic; with two BSDFs, ``two_sided`` with a ``back``), textures ``bitmap``
(``wrap_mode`` → ``wrap``; to_uv's scale and translation → ``scale``, ``offset``)
and ``checkerboard`` (Mitsuba's checkerboard is 2×2 checks of the unit square, written for Mitsuba's v;
`mitsuba_uv` turns it for the shapes whose v clfarm holds as 1 − v), ``mesh_attribute``
``vertex_color`` as a diffuse reflectance (a PLY's vertex colours: `VERTEX_COLOR`),
the filters ``box``, ``tent``, ``gaussian`` (radius 4σ), ``mitchell``,
``catmullrom`` (Mitchell B=0, C=0.5).

Maps (`mitsuba_maps`): a textured ``alpha`` → ``roughness_texture`` of √α,
``normalmap`` → ``normal_map``, ``mask`` → ``opacity`` cut at 0.5.

A rough plugin's ``distribution`` (``beckmann``, Mitsuba's default, or ``ggx``) is
kept exactly; ``sample_visible`` is ignored (it changes only the variance).

Approximated, with a warning naming the element: anisotropic alphas
(clfarm's tangent follows the normal); ``roughplastic`` (→ ``rough_plastic``, a
textured diffuse_reflectance too: its base lit through the smooth coat's Fresnel
transmittance; alpha below 1e-4: the smooth ``plastic``); ``bumpmap`` (dropped); ``mask``'s partial opacities (cut
at 0.5); sampled and blackbody spectra (converted once to RGB by `service.scene.spectra`).
Emitters, sensors and shapes: `service.importers.mitsuba`. Anything else is
refused, naming the element and the plugin.
"""

from __future__ import annotations

import numpy as np

from ..scene.conductor_presets import conductor_preset, names
from ..scene.materials import ALPHA_MIN
from ..scene.spectra import _tables as spectra_tables
from ..scene.spectra import blackbody_rgb, emission_spectrum_rgb, planck, reflectance_spectrum_rgb
from . import mitsuba_maps
from .errors import ImportRefused
from .mitsuba_objects import Obj, Spectrum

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

    def __init__(self, warnings: list[str], add_file, derive_file=None, max_texels: int | None = None):
        self.warnings = warnings
        self.add_file = add_file  # (uri, where) -> the scene's file name
        self.derive_file = derive_file  # (uri, where, suffix, make(bytes) -> bytes) -> the name of a file made from it
        self.max_texels = max_texels  # Limits.max_texture_texels: an image a mapping decodes is refused past it, undecoded

    def warn(self, obj: Obj, text: str) -> None:
        self.warnings.append(f"{obj.type} {obj.label()}: {text}")


def ior(obj: Obj, name: str, default: str) -> float:
    value = obj.get(name, default, ("float", "string", "integer"))
    if isinstance(value, str):
        if value.lower() not in IOR:
            raise ImportRefused(f"{obj.label()}: {name} '{value}' is not a known material (known: {', '.join(sorted(IOR))})")
        return IOR[value.lower()]
    return float(value)


EMISSIVE = ("radiance", "intensity", "irradiance")  # the properties that hold emitted light (the rest: reflectances)


def rgb(obj: Obj, name: str, default: float, ctx: Context | None = None) -> list[float]:
    """An RGB triple of an ``rgb``, one-value ``spectrum`` or ``float``; a sampled or blackbody spectrum
    converted by `service.scene.spectra` (as an emission for radiance/intensity/irradiance, else as a reflectance)."""
    value = obj.get(name, None, ("rgb", "spectrum", "float"))
    if value is None:
        tex = obj.child("texture", name)
        if tex is not None:
            raise ImportRefused(f"{tex.label()}: a texture is not supported for '{name}' of {obj.label()}")
        return [default] * 3
    if isinstance(value, Spectrum):
        return _spectrum_rgb(obj, name, value, ctx)
    if name in EMISSIVE and obj.props[name][0] == "spectrum":
        # Mitsuba 3.9.1's RGB variants take one number as a spectrum of an emitter for a flat (illuminant E) spectrum,
        # not white: linear sRGB (1.2048, 0.9483, 0.9089) per unit (probed: mi.traverse of a point's intensity; a float
        # or an rgb stays as it is, a reflectance's one-number spectrum is its grey). bench/scene_fuzz.py round 9, 9013:
        # a point light's <spectrum value="199"/> rendered white, 0.85 / 1.07 / 1.11 of Mitsuba's means
        return list(emission_spectrum_rgb([[360.0, float(value[0])], [830.0, float(value[0])]]))
    return [float(value)] * 3 if isinstance(value, float) else [float(v) for v in value]


def _spectrum_rgb(obj: Obj, name: str, value: Spectrum, ctx: Context | None) -> list[float]:
    where = f"'{name}' of {obj.label()}"
    try:
        if value.kelvin is not None:
            if name not in EMISSIVE:
                raise ImportRefused(f"{where}: a blackbody spectrum is an emission (radiance, intensity or irradiance)")
            out = blackbody_rgb(value.kelvin, mitsuba_blackbody_luminance(value.kelvin))
        elif name in ("eta", "k"):
            raise ImportRefused(f"{where}: a sampled spectrum is not supported for a complex index (give rgb, or a material preset)")
        elif name in EMISSIVE:
            out = emission_spectrum_rgb(value.samples)
        else:
            # Mitsuba 3.9.1 takes a sampled spectrum as 0 outside its samples (its RGB variants' conversion skips those
            # wavelengths, its spectral ones' irregular spectrum is 0 there): a reflectance of 450-650 nm is no bluer
            # for its 0.9 at 450 (bench/scene_fuzz.py round 9, 9001: clfarm's held ends 1.04 of Mitsuba's blue)
            out = reflectance_spectrum_rgb(value.samples, zero_outside=True)
    except ValueError as e:
        raise ImportRefused(f"{where}: {e}") from None
    if ctx is not None:
        ctx.warn(
            obj,
            f"the spectrum of '{name}' converted to linear sRGB {[round(c, 5) for c in out]} once (CIE 1931 2°, "
            "service.scene.spectra); Mitsuba's spectral variants render it per wavelength",
        )
    return list(out)


def mitsuba_blackbody_luminance(kelvin: float) -> float:
    """The luminance Y of Mitsuba 3's ``blackbody`` spectrum: Planck's law per nanometre (its 1e-9 factor),
    0 outside 360–830 nm, Y = ∫B·ȳ dλ / ∫ȳ dλ (what its spectral film integrates)."""
    lam, cmfs, _ = spectra_tables()
    return float(planck(lam, kelvin) * 1e-9 @ cmfs[:, 1] / cmfs[:, 1].sum())


VERTEX_COLOR = {"type": "mesh_attribute", "name": "vertex_color"}
"""A diffuse reflectance that is Mitsuba's ``mesh_attribute`` texture of ``vertex_color``: a stand-in that
mitsuba.py's shape turns into its PLY's ``vertex_colors`` times a white reflectance (clfarm's vertex colours
multiply the reflectance)."""


def reflectance(obj: Obj, name: str, default: float, ctx: Context, vertex_color: bool = False):
    """An RGB triple, or the clfarm texture of a nested ``<texture name=...>``; ``vertex_color``: a
    ``mesh_attribute`` texture of ``vertex_color`` is admitted (as VERTEX_COLOR)."""
    tex = obj.child("texture", name)
    if tex is not None and tex.type == "mesh_attribute" and vertex_color:
        attribute = tex.get("name", None, ("string",))
        if attribute != "vertex_color":
            raise ImportRefused(f"{tex.label()}: the mesh_attribute '{attribute}' is not supported (vertex_color of a ply shape)")
        return dict(VERTEX_COLOR)
    if tex is not None:
        return texture(tex, ctx)
    return [min(max(v, 0.0), 1.0) for v in rgb(obj, name, default, ctx)]


# -- textures --------------------------------------------------------------------------------
MITSUBA_WRAP = {"repeat": "repeat", "mirror": "mirror", "clamp": "clamp"}
"""Mitsuba's bitmap ``wrap_mode`` → clfarm's texture ``wrap`` (the same three lattices)."""


def _uv_transform(obj: Obj, ctx: Context) -> tuple[list[float], list[float]]:
    """to_uv's (scale, translation) in (u, v): Mitsuba looks up at (su·u + tu, sv·v + tv)."""
    m = obj.get("to_uv", None, ("transform",))
    if m is None:
        return [1.0, 1.0], [0.0, 0.0]
    m = np.asarray(m)
    if abs(m[0, 1]) > 1e-9 or abs(m[1, 0]) > 1e-9 or m[0, 0] <= 0 or m[1, 1] <= 0:
        ctx.warn(obj, "to_uv: only a positive scale and a translation are supported; the rotation or flip dropped")
    return [float(max(abs(m[0, 0]), 1e-6)), float(max(abs(m[1, 1]), 1e-6))], [float(m[0, 3]), float(m[1, 3])]


def texture(obj: Obj, ctx: Context) -> dict:
    if obj.type == "bitmap":
        uri = obj.get("filename", None, ("string",))
        if uri is None:
            raise ImportRefused(f"{obj.label()}: a bitmap needs filename")
        scale, (tu, tv) = _uv_transform(obj, ctx)
        # Mitsuba puts image row 0 at v = 0, clfarm at v = 1; the shapes that carry a bitmap here
        # (a rectangle as a mesh, an OBJ) hold v' = 1 − v. clfarm then reads row 1 − W(sv·v' + ov) where
        # Mitsuba reads W(sv·v + tv); with ov = 1 − sv − tv that is 1 − W(1 − x) = W(x) for every wrap mode.
        out = {"type": "image", "file": ctx.add_file(uri, obj.label()), "scale": scale}
        if (tu, tv) != (0.0, 0.0) or scale[1] != 1.0:
            out["offset"] = [tu, 1.0 - scale[1] - tv]
        out["colorspace"] = "linear" if obj.get("raw", False, ("boolean",)) else "auto"
        out["filter"] = "nearest" if obj.get("filter_type", "bilinear", ("string",)) == "nearest" else "bilinear"
        mode = obj.get("wrap_mode", "repeat", ("string",))
        if mode not in MITSUBA_WRAP:
            raise ImportRefused(f"{obj.label()}: wrap_mode '{mode}' is not one of repeat, mirror, clamp")
        if mode != "repeat":
            out["wrap"] = MITSUBA_WRAP[mode]
        return out
    if obj.type == "checkerboard":
        color0 = [min(max(v, 0.0), 1.0) for v in rgb(obj, "color0", 0.4, ctx)]
        color1 = [min(max(v, 0.0), 1.0) for v in rgb(obj, "color1", 0.2, ctx)]
        scale, offset = _uv_transform(obj, ctx)
        out = {"type": "checkerboard", "color0": color0, "color1": color1, "checks": [2, 2], "scale": scale}
        if offset != [0.0, 0.0]:
            out["offset"] = offset  # for Mitsuba's own v: a shape whose v is turned reads mitsuba_uv.turned_checkerboard
        return out
    raise ImportRefused(
        f"{obj.label()}: the texture plugin '{obj.type}' is not supported (bitmap, checkerboard; mesh_attribute vertex_color "
        "as a diffuse reflectance)"
    )


def emission_checkerboard(obj: Obj, ctx: Context) -> tuple[list[float], dict]:
    """(emission, emission_texture) of a shape for a ``checkerboard`` area-emitter ``radiance``.

    clfarm's checkerboard holds colours in [0, 1] and its ``emission_texture`` multiplies ``emission``: the
    grey emission is the checkerboard's largest component s and the colours are Mitsuba's divided by s, so
    their product is Mitsuba's radiance exactly (negative colours clamped to 0; colours above 1, which Mitsuba
    3.9.1's RGB variants refuse, kept)."""
    colors = [[max(v, 0.0) for v in rgb(obj, name, default, ctx)] for name, default in (("color0", 0.4), ("color1", 0.2))]
    peak = max(max(c) for c in colors)
    scale, offset = _uv_transform(obj, ctx)
    if peak <= 0.0:
        return [0.0, 0.0, 0.0], {}
    out = {"type": "checkerboard", "color0": [v / peak for v in colors[0]], "color1": [v / peak for v in colors[1]]}
    out.update(checks=[2, 2], scale=scale)
    if offset != [0.0, 0.0]:
        out["offset"] = offset  # for Mitsuba's own v, as `texture`'s checkerboard
    return [peak] * 3, out


# -- BSDFs -------------------------------------------------------------------------------------
def _tint(obj: Obj, name: str, ctx: Context) -> list[float]:
    return [min(max(v, 0.0), 1.0) for v in rgb(obj, name, 1.0, ctx)]


def _fresnel(obj: Obj, ctx: Context) -> dict | None:
    """A conductor's index: ``{"material": preset}`` or ``{"eta", "k"}``; None: Mitsuba's ``none`` (F = 1)."""
    preset = obj.get("material", None, ("string",))
    if "eta" in obj.props or "k" in obj.props:
        eta, k = rgb(obj, "eta", 0.0, ctx), rgb(obj, "k", 1.0, ctx)
        if min(eta) <= 0.0:
            ctx.warn(obj, f"eta {list(eta)} has a component <= 0; clamped to 1e-4")
        return {"eta": [max(float(v), 1e-4) for v in eta], "k": [float(v) for v in k]}
    if preset is None or preset == "none":
        return None
    try:
        conductor_preset(preset)
    except KeyError:
        raise ImportRefused(f"{obj.label()}: material '{preset}' is not a known conductor (one of {', '.join(names())})") from None
    return {"material": preset}


def _conductor(obj: Obj, ctx: Context) -> dict:
    tint = _tint(obj, "specular_reflectance", ctx)
    index = _fresnel(obj, ctx)
    if index is None:
        # Mitsuba's conductor without a material: a perfect mirror; one-sided, as all Mitsuba's conductors
        return {"type": "mirror", "reflectance": tint, "two_sided": False}
    if "material" in index:
        eta, k = conductor_preset(index["material"])
        index = {"eta": list(eta), "k": list(k)}
    return {"type": "conductor", **index, "tint": tint, "two_sided": False}


def _roughness(obj: Obj, ctx: Context) -> dict | None:
    """The microfacet fields of a rough plugin: ``distribution`` and ``alpha`` or ``alpha_u``/``alpha_v`` (or a
    roughness texture); None: smooth (alpha < 1e-4). ``sample_visible`` is ignored: it changes the variance, not the image."""
    distribution = _distribution(obj)
    rough = _alphas(obj, ctx)
    if rough is None:
        return None
    return {"distribution": distribution, **rough} if distribution == "beckmann" else rough  # ggx: the default


def _distribution(obj: Obj) -> str:
    """Mitsuba's ``distribution`` (default ``beckmann``, case-insensitive as Mitsuba reads it)."""
    distribution = str(obj.get("distribution", "beckmann", ("string",))).lower()
    if distribution not in ("beckmann", "ggx"):
        raise ImportRefused(f'{obj.label()}: distribution {distribution!r} must be "beckmann" or "ggx"')
    return distribution


def _alphas(obj: Obj, ctx: Context) -> dict | None:
    """``alpha`` or ``alpha_u``/``alpha_v`` (or a textured alpha) of a rough plugin; None: smooth (alpha < 1e-4)."""
    if "alpha_u" in obj.props or "alpha_v" in obj.props:
        au, av = obj.number("alpha_u", 0.1), obj.number("alpha_v", 0.1)
        if obj.children_of("texture"):
            raise ImportRefused(f"{obj.label()}: a textured roughness is not supported")
        ctx.warn(obj, "anisotropic: alpha_u runs along clfarm's shading tangent (which follows the normal), not Mitsuba's dp/du")
        alphas = {"alpha_u": min(max(au, ALPHA_MIN), 1.0), "alpha_v": min(max(av, ALPHA_MIN), 1.0)}
        return alphas if max(au, av) >= ALPHA_MIN else None
    tex = obj.child("texture", "alpha")
    if tex is not None:
        return {"roughness_texture": mitsuba_maps.roughness_texture(tex, ctx, texture)}
    alpha = obj.number("alpha", 0.1)
    if alpha > 1.0:
        ctx.warn(obj, f"alpha {alpha:g} clamped to 1 (clfarm's largest)")
    if alpha < ALPHA_MIN:
        return None
    return {"alpha": min(alpha, 1.0)}


def _rough_conductor(obj: Obj, ctx: Context) -> dict:
    rough = _roughness(obj, ctx)
    if rough is None:
        ctx.warn(obj, "alpha below 1e-4: rendered as the smooth conductor")
        return _conductor(obj, ctx)
    index = _fresnel(obj, ctx)
    if index is None:
        index = {"base_color": [1.0, 1.0, 1.0]}  # Mitsuba's material "none": F = 1 at every angle (Schlick with F0 = 1)
    return {"type": "rough_conductor", **rough, **index, "specular_reflectance": _tint(obj, "specular_reflectance", ctx)}


def _iors(obj: Obj, int_default: str, ext_default: str) -> dict:
    int_ior, ext_ior = ior(obj, "int_ior", int_default), ior(obj, "ext_ior", ext_default)
    if abs(int_ior / ext_ior - 1.0) < 1e-4:
        raise ImportRefused(f"{obj.label()}: int_ior / ext_ior = {int_ior / ext_ior:g}; an index-matched surface is invisible")
    for name, v in (("int_ior", int_ior), ("ext_ior", ext_ior)):
        if not 1.0 <= v <= 10.0:
            raise ImportRefused(f"{obj.label()}: {name} {v:g} must lie in [1, 10]")
    return {"int_ior": int_ior, "ext_ior": ext_ior}


def _dielectric(obj: Obj, ctx: Context) -> dict:
    eta = ior(obj, "int_ior", "bk7") / ior(obj, "ext_ior", "air")
    if eta <= 1.0:
        raise ImportRefused(f"{obj.label()}: int_ior / ext_ior = {eta:g}; clfarm's dielectric needs it > 1")
    refl, trans = rgb(obj, "specular_reflectance", 1.0, ctx), rgb(obj, "specular_transmittance", 1.0, ctx)
    if refl != trans:
        ctx.warn(obj, "specular_reflectance and specular_transmittance differ; both rendered as specular_transmittance")
    return {"type": "dielectric", "ior": min(eta, 10.0), "tint": [min(max(v, 0.0), 1.0) for v in trans]}


def _rough_dielectric(obj: Obj, ctx: Context) -> dict:
    rough = _roughness(obj, ctx)
    if rough is None:
        ctx.warn(obj, "alpha below 1e-4: rendered as the smooth dielectric")
        return _dielectric(obj, ctx)
    return {
        "type": "rough_dielectric",
        **rough,
        **_iors(obj, "bk7", "air"),
        "specular_reflectance": _tint(obj, "specular_reflectance", ctx),
        "specular_transmittance": _tint(obj, "specular_transmittance", ctx),
    }


def _thin_dielectric(obj: Obj, ctx: Context) -> dict:
    return {
        "type": "thin_dielectric",
        **_iors(obj, "bk7", "air"),
        "specular_reflectance": _tint(obj, "specular_reflectance", ctx),
        "specular_transmittance": _tint(obj, "specular_transmittance", ctx),
    }


def _plastic(obj: Obj, ctx: Context) -> dict:
    """Mitsuba's smooth plastic: clfarm's plastic, term for term (its diffuse_reflectance an RGB or a texture)."""
    out = {
        "type": "plastic",
        "diffuse_reflectance": reflectance(obj, "diffuse_reflectance", 0.5, ctx),
        "specular_reflectance": _tint(obj, "specular_reflectance", ctx),
    }
    out.update(_iors(obj, "polypropylene", "air"))
    if obj.get("nonlinear", False, ("boolean",)):
        out["nonlinear"] = True
    return out


def _rough_plastic(obj: Obj, ctx: Context) -> dict:
    """Mitsuba's roughplastic: clfarm's rough_plastic, exact for a scalar alpha (worker/rough_coat_transmittance.py
    tabulates the rough coat as Mitsuba does; tests/data/import/mitsuba/rough_plastic.xml)."""
    rough = _roughness(obj, ctx)
    if rough is None:
        ctx.warn(obj, "alpha below 1e-4: rendered as the smooth plastic")
        return _plastic(obj, ctx)
    if "roughness_texture" in rough:
        ctx.warn(
            obj,
            "a textured alpha (Mitsuba's roughplastic takes a scalar one): the diffuse base is lit through the smooth "
            "coat's Fresnel transmittance, not the rough coat's tabulated one",
        )
    elif "alpha_u" in rough:
        ctx.warn(
            obj,
            "anisotropic (Mitsuba's roughplastic refuses it): the diffuse base is lit through the isotropic coat of "
            "alpha sqrt(alpha_u alpha_v)",
        )
    return {**_plastic(obj, ctx), "type": "rough_plastic", **rough}


def _nested(obj: Obj) -> Obj:
    inner = obj.children_of("bsdf")
    if len(inner) != 1:
        raise ImportRefused(f"{obj.label()}: needs exactly one nested <bsdf> (it has {len(inner)})")
    return inner[0]


WRAPPABLE = ("rough_conductor", "rough_plastic", "plastic", "gltf_pbr")  # clfarm's two_sided wraps these; diffuse/blinn_phong have a flag


REFLECTIVE = ("diffuse", "mirror", "conductor", "rough_conductor", "rough_plastic", "plastic")
"""The clfarm types of the BSDFs Mitsuba's twosided takes (it refuses a transmitting one): two_sided's faces."""


def _face(obj: Obj, ctx: Context) -> dict:
    """One face of a twosided with two BSDFs: a reflective clfarm material (its own sides are the wrapper's)."""
    m = bsdf(obj, ctx)
    if m["type"] not in REFLECTIVE:
        raise ImportRefused(f"{obj.label()}: a twosided face must only reflect (Mitsuba's twosided refuses '{obj.type}' too)")
    m.pop("two_sided", None)
    return m


def _two_sided(obj: Obj, ctx: Context) -> dict:
    inner = obj.children_of("bsdf")
    if len(inner) > 2 or not inner:
        raise ImportRefused(f"{obj.label()}: needs one or two nested <bsdf> (it has {len(inner)})")
    if len(inner) == 2:  # Mitsuba's front and back BSDFs: clfarm's two_sided with a back face's material
        front, back = _face(inner[0], ctx), _face(inner[1], ctx)
        if "opacity" in back:
            raise ImportRefused(f"{inner[1].label()}: a mask on a twosided's back BSDF is not supported (mask the twosided)")
        if "opacity" in front:
            ctx.warn(inner[0], "the front BSDF's mask cuts the surface out from both sides (Mitsuba's: from the front only)")
        return {"type": "two_sided", "bsdf": front, "back": back}
    m = bsdf(inner[0], ctx)
    if "two_sided" in m:
        m["two_sided"] = True
    elif m["type"] in WRAPPABLE:
        m = {"type": "two_sided", "bsdf": m}
    return m


def bsdf(obj: Obj, ctx: Context) -> dict:
    """The clfarm material of a Mitsuba BSDF."""
    t = obj.type
    if t == "diffuse":
        return {"type": "diffuse", "reflectance": reflectance(obj, "reflectance", 0.5, ctx, vertex_color=True), "two_sided": False}
    if t == "twosided":
        return _two_sided(obj, ctx)
    if t == "conductor":
        return _conductor(obj, ctx)
    if t == "roughconductor":
        return _rough_conductor(obj, ctx)
    if t == "dielectric":
        return _dielectric(obj, ctx)
    if t == "roughdielectric":
        return _rough_dielectric(obj, ctx)
    if t == "thindielectric":
        return _thin_dielectric(obj, ctx)
    if t == "plastic":
        return _plastic(obj, ctx)
    if t == "roughplastic":
        return _rough_plastic(obj, ctx)
    if t == "normalmap":
        return mitsuba_maps.normal_map(obj, bsdf(_nested(obj), ctx), ctx, texture)
    if t == "mask":
        return mitsuba_maps.mask(obj, bsdf(_nested(obj), ctx), ctx, texture, lambda o, name, default: o.number(name, default))
    if t == "bumpmap":
        ctx.warn(obj, "the bumpmap dropped (clfarm has normal maps, no bump maps); the nested BSDF rendered as is")
        return bsdf(_nested(obj), ctx)
    raise ImportRefused(f"{obj.label()}: the BSDF plugin '{t}' is not supported")


# -- film's reconstruction filter, integrator ----------------------------------------------------
def rfilter(obj: Obj | None, ctx: Context) -> dict:
    if obj is None:
        return {"type": "gaussian", "sigma": 0.5, "radius": 2.0}  # hdrfilm's default: gaussian, stddev 0.5
    t = obj.type
    if t == "box":
        if "radius" in obj.props:  # read here so that the unread-property warning does not repeat this one
            obj.get("radius")
            ctx.warn(
                obj,
                "'radius' dropped: Mitsuba 3.9.1's box filter has no radius (it refuses the scene; its box reaches 0.5 "
                "pixels each way), rendered with 0.5",
            )
        return {"type": "box", "radius": 0.5}
    if t == "tent":
        return {"type": "tent", "radius": obj.number("radius", 1.0)}
    if t == "gaussian":
        sigma = obj.number("stddev", 0.5)
        return {"type": "gaussian", "sigma": sigma, "radius": 4.0 * sigma}  # Mitsuba cuts its Gaussian at 4 sigma
    if t == "mitchell":
        return {"type": "mitchell", "radius": 2.0, "b": obj.number("B", 1.0 / 3.0), "c": obj.number("C", 1.0 / 3.0)}
    if t == "catmullrom":
        return {"type": "mitchell", "radius": 2.0, "b": 0.0, "c": 0.5}
    if t == "lanczos":  # Mitsuba's lanczos: radius = lobes, sinc(x)·sinc(x/lobes) (exact since round 6 of scene_fuzz)
        lobes = int(obj.number("lobes", 3))
        if not 1 <= lobes <= 16:
            raise ImportRefused(f"{obj.label()}: lobes {lobes} must lie in [1, 16]")
        return {"type": "lanczos", "radius": float(lobes)}
    raise ImportRefused(f"{obj.label()}: the reconstruction filter '{t}' is not supported")


def integrator(obj: Obj | None, ctx: Context, max_depth_limit: int, delta_emitters: tuple[str, ...] = ()) -> dict:
    """The clfarm integrator of Mitsuba's; ``delta_emitters``: the types of the scene's point, spot and directional
    emitters (Mitsuba's ``direct`` counts them ``emitter_samples`` times: `direct_samples`)."""
    if obj is None:
        return {"type": "path", "max_depth": max_depth_limit, "rr_depth": 5}
    t = obj.type
    depth = int(obj.number("max_depth", -1))
    if depth == 0:  # Mitsuba's path integrator returns black (path.cpp: max_depth 0 renders nothing)
        raise ImportRefused(f"{obj.label()}: max_depth 0 renders nothing (Mitsuba's image is black); give max_depth >= 1 or -1")
    if obj.number("rr_depth", 5) <= 0:  # Mitsuba refuses it too
        raise ImportRefused(f"{obj.label()}: rr_depth must be greater than zero (Mitsuba refuses {obj.number('rr_depth', 5):g})")
    out = {"type": "path", "max_depth": max_depth_limit if depth < 0 else max(depth, 1), "rr_depth": max(int(obj.number("rr_depth", 5)), 1)}
    if obj.get("hide_emitters", False, ("boolean",)):
        out["hide_emitters"] = True
    if t == "path":
        return out
    if t == "direct":
        ctx.warn(obj, "rendered with the path tracer at max_depth 2 (direct light)")
        direct_samples(obj, ctx, delta_emitters)
        return {**out, "max_depth": 2, "rr_depth": 5}
    ctx.warn(obj, f"the '{t}' integrator is rendered with the path tracer (or choose one with --integrator)")
    return out


def direct_samples(obj: Obj, ctx: Context, delta_emitters: tuple[str, ...]) -> None:
    """Mitsuba's direct integrator's ``emitter_samples`` and ``bsdf_samples`` (``shading_samples`` their default):
    read, since with MIS they change only the noise, but for two rules of Mitsuba 3.9.1's direct.cpp that change the
    image, which warn. Its emitter-sampling weight is 1 for a delta emitter (``select(ds.delta, 1, mis · 1/N)``), so
    a point, spot or directional light is counted ``emitter_samples`` times (probed: a diffuse floor under a point or
    a directional light renders 2.000× and 3.000× at 2 and 3, an area light 1.000×; bench/scene_fuzz.py round 8:
    8038, 8059, 8100 at 0.53 of Mitsuba's mean); and 0 emitter samples leave the delta lights out, 0 BSDF samples
    the emitters a smooth mirror or glass shows (clfarm's path tracer keeps both)."""
    shading = int(obj.number("shading_samples", 1))
    n_emitter, n_bsdf = int(obj.number("emitter_samples", shading)), int(obj.number("bsdf_samples", shading))
    if n_emitter < 0 or n_bsdf < 0:
        raise ImportRefused(f"{obj.label()}: emitter_samples and bsdf_samples must be >= 0 (got {n_emitter}, {n_bsdf})")
    if n_emitter != 1 and delta_emitters:
        kinds = ", ".join(sorted(set(delta_emitters)))
        ctx.warn(
            obj,
            f"emitter_samples {n_emitter}: Mitsuba 3.9.1's direct integrator counts each delta emitter ({kinds}) "
            f"emitter_samples times (its light {n_emitter}× what the path tracer renders); clfarm renders it once",
        )
    if n_bsdf == 0:
        ctx.warn(obj, "bsdf_samples 0: Mitsuba's direct integrator shows no emitter in a smooth mirror or glass; clfarm does")
