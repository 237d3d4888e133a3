"""Surface materials (BSDFs). Emission is not a material: it belongs to a shape.

* ``diffuse``      Lambertian, f = ρ/π; importance-sampled by a cosine-weighted hemisphere.
* ``blinn_phong``  f = kd/π + ks·(n+8)/(8π)·(N·H)^n (energy-normalised Blinn-Phong: Real-Time
                   Rendering, 4th ed., §9.8); samples the half vector from (n+1)/(2π)·cos^n θ_h, or the diffuse
                   lobe, chosen by the lobes' weights. kd + ks must not exceed 1 per channel.
* ``phong``        f = kd/π + ks·(n+2)/(2π)·(R·wi)^n, R the mirror direction of wo (the energy-normalised
                   "modified Phong" of Lafortune & Willems 1994); samples wi about R from (n+1)/(2π)·cos^n α, or
                   the diffuse lobe, chosen by the lobes' weights. kd + ks must not exceed 1 per channel. Its
                   ``ambient`` colour (default black) is the classic constant term k_a·I_a, for matching
                   classic renders: the path integrator adds it, times the path throughput, wherever a path
                   scatters off the surface (within ``max_depth``), as if the surface emitted it in every
                   direction: non-physical (it adds light no light source emitted). RGB only, no textures;
                   the path integrator only (photon and volume refuse it).
* ``mirror``       ideal specular reflection scaled by ``reflectance``.
* ``conductor``    ideal specular reflection with the Fresnel reflectance of a metal of
                   complex index ``eta + i·k`` (per RGB channel), times ``tint``.
* ``dielectric``   smooth glass: Snell refraction n_i sin θ_i = n_t sin θ_t with Fresnel
                   reflectance; reflection or refraction chosen with probability F.
* ``rough_conductor``  a GGX (or Beckmann) microfacet metal (kernels/bsdfs/rough_conductor.cl): a complex
                   index per RGB channel (a named ``material`` preset, or ``eta``/``k``), or a
                   reflectance colour (``base_color`` with the F82 tint, Hoffman 2023).
* ``rough_dielectric`` GGX (or Beckmann) reflection and refraction (Walter et al. 2007).
* ``thin_dielectric``  a smooth pane of negligible thickness (a window): reflects, or passes
                   straight through; both lobes are deltas.
* ``plastic``      a Lambertian base under a smooth dielectric coat (Mitsuba 3's ``plastic``, exactly:
                   kernels/bsdfs/plastic.cl): the coat's Fresnel reflection, a delta lobe, plus the base
                   seen through the coat; sampled by lobe. bdpt, photon and volume refuse it.
* ``rough_plastic``    a Lambertian base under a GGX- (or Beckmann-) rough dielectric coat: Mitsuba 3's
                   roughplastic, the base lit through the rough coat's tabulated
                   transmittance (worker/rough_coat_transmittance.py; with a
                   roughness_texture, the smooth coat's 1 − F).
* ``gltf_pbr``     glTF 2.0's metallic-roughness model (base colour, metallic, roughness,
                   F0 = 0.04 for the dielectric part).
* ``two_sided``    a wrapper: its ``bsdf`` (a material that only reflects) shaded on the back face as on
                   the front, or, with ``back``, another material on the back face (Mitsuba's twosided
                   with two BSDFs; the worker stores the back one's record after the front one's and the
                   hit takes it where the ray meets the back face: kernels/scene/scene_data.cl).

Roughness. The microfacet materials take a perceptual ``roughness`` r with GGX
α = r² (glTF 2.0, Disney), or the distribution's own ``alpha`` (Mitsuba's
parameter, the same number a Mitsuba scene has), or ``alpha_u``/``alpha_v`` (or
``roughness: [u, v]``) for an anisotropic surface (u along the surface's tangent).
A smooth surface is the exact delta material (``conductor``, ``dielectric``): a
rough material refuses roughness 0 (α must be ≥ 1e-4), it never becomes GGX with
α → 0.

Distribution. ``distribution: "ggx"`` (the default; Trowbridge-Reitz, long-tailed)
or ``"beckmann"`` (Gaussian slopes: Mitsuba 3's default, shorter highlights' tails)
on rough_conductor, rough_dielectric and rough_plastic; the same α (and α = r²)
means the same thing for both (the RMS slope is α/√2 for Beckmann). Beckmann's
Smith G1 is Mitsuba 3's rational approximation (< 0.35 % from the exact erf form),
so that a Mitsuba scene's image matches; gltf_pbr is GGX, as glTF specifies.

Shadowing. rough_conductor, rough_dielectric and rough_plastic use Smith's
separable masking-shadowing G1(wo)·G1(wi), as Mitsuba 3's roughconductor,
roughdielectric and roughplastic do, so that the same scene renders the same
image in both; gltf_pbr uses it too, as the glTF specification's formula does.
(The height-correlated G2 of microfacet.cl is a little brighter at grazing angles.)

One-sided. rough_conductor, rough_plastic, plastic and gltf_pbr are black from behind, as
Mitsuba's BSDFs are; wrap them in ``two_sided``. The dielectrics are two-sided by
nature.

Surface maps (every material; docs/surface-maps.md is the manual):

* ``roughness_texture`` (rough_conductor, rough_dielectric, rough_plastic): the
  perceptual roughness r in the texture's first channel (linear), α = r² both ways.
* ``metallic_roughness_texture`` (gltf_pbr): glTF's metallicRoughnessTexture, G ×
  ``roughness``, B × ``metallic``; ``base_color_texture``: × ``base_color``.
* ``normal_map``: a tangent-space normal map (x along the surface's +u tangent, y
  along +v, z the normal; RGB = (n + 1)/2), its x and y scaled by ``normal_scale``.
  The tangent frame: a mesh's ``tangents`` (glTF's TANGENT), or computed at load
  in the MikkTSpace convention (worker/tangents.py), or a sphere's ∂p/∂u.
* ``opacity`` with ``alpha_cutoff`` (glTF's alphaMode MASK): where the texture's
  alpha (its first channel if it has no alpha) is below the cutoff the surface is
  not there, for every ray: camera, shadow, photon and volume rays.
* anisotropic roughness (``alpha_u`` ≠ ``alpha_v``) runs along the surface's uv
  tangent (u) and bitangent (v) where the surface has them.

Data textures (roughness, metallic-roughness, normal maps, opacity) are linear:
their ``colorspace: auto`` reads 8-bit images without the sRGB decoding a colour
texture gets.

``reflectance`` (diffuse), ``kd`` (blinn_phong) and ``diffuse_reflectance`` (plastic,
rough_plastic) may be a texture instead of an RGB triple (`service.scene.textures`); a
Blinn-Phong ``kd`` texture is clamped to 1 − ks per channel, so that the energy bound
holds, the others to 1; a plastic's ``nonlinear`` series is taken per texel.

``two_sided`` (diffuse, blinn_phong): shade the back face as if it were the front
(the default, as most users expect); false makes the back face black, as
Mitsuba's one-sided BSDFs do.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from .conductor_presets import conductor_preset, names
from .textures import Reflectance, Texture
from .types import RGB, Albedo, ContractModel

MAP_FIELDS = ("normal_map", "opacity", "roughness_texture", "metallic_roughness_texture", "base_color_texture")
"""The surface-map fields: the photon and volume integrators refuse all but `opacity` (scene.py)."""


def material_textures(m) -> list[tuple[tuple[str, ...], Texture]]:
    """(key path inside the material, texture) of every texture of material m: its
    colour texture (``textures()``), its maps, and a two_sided wrapper's bsdf's and back's."""
    if isinstance(m, TwoSided):
        back = [] if m.back is None else [(("back", *k), t) for k, t in material_textures(m.back)]
        return [(("bsdf", *k), t) for k, t in material_textures(m.bsdf)] + back
    out = [((f,), t) for f, t in getattr(m, "textures", dict)().items()]
    return out + [((f,), t) for f, t in getattr(m, "map_textures", dict)().items()]


class SurfaceMaps(ContractModel):
    """The maps every material takes: a normal map and an alpha mask."""

    normal_map: Texture | None = Field(
        default=None,
        description="tangent-space normal map: RGB = (n + 1) / 2 with x along the surface's +u tangent, y along +v, "
        "z along the normal (OpenGL / glTF convention); linear data",
    )
    normal_scale: float = Field(
        default=1.0, ge=0.0, le=100.0, description="scales the normal map's x and y before normalising (glTF normalTexture.scale)"
    )
    normal_bitangent: Literal["uv", "cross"] = Field(
        default="uv",
        description="the normal map's y axis on a mesh: `uv` along +v (B = ±N × T by the uv layout's handedness: glTF, "
        "MikkTSpace), `cross` N × T whatever the layout (Mitsuba 3's frame: dp/du, N × dp/du; its importer sets it)",
    )
    opacity: Texture | None = Field(
        default=None,
        description="alpha mask (cut-out, glTF alphaMode MASK): the image's alpha channel, or its first channel "
        "if it has none; the surface is absent where it is below `alpha_cutoff`, for every ray",
    )
    alpha_cutoff: float = Field(default=0.5, ge=0.0, le=1.0, description="with `opacity`: cut out below this (glTF alphaCutoff)")

    @field_validator("opacity")
    @classmethod
    def _mask_repeats(cls, value):
        # the intersection core's alpha masks (worker/alpha_masks.py) look up (su·u, sv·v), repeating
        if value is not None and (value.wrap_modes() != ("repeat", "repeat") or tuple(value.offset) != (0.0, 0.0)):
            raise ValueError("an alpha mask repeats and takes no offset: leave out wrap and offset")
        return value

    def map_textures(self) -> dict[str, Texture]:
        """The textures of the maps the material has (MAP_FIELDS), by field name."""
        out: dict[str, Texture] = {}
        for name in MAP_FIELDS:
            value = getattr(self, name, None)
            if value is not None:
                out[name] = value
        return out


class Diffuse(SurfaceMaps):
    type: Literal["diffuse"] = Field(default="diffuse", description="`diffuse`: Lambertian, f = ρ/π")
    reflectance: Reflectance = Field(default=(0.5, 0.5, 0.5), description="linear-RGB albedo, or a texture")
    two_sided: bool = Field(default=True, description="shade the back face as the front; false: the back face is black")

    def textures(self) -> dict[str, Texture]:
        return {} if isinstance(self.reflectance, tuple) else {"reflectance": self.reflectance}


class BlinnPhong(SurfaceMaps):
    type: Literal["blinn_phong"] = Field(default="blinn_phong", description="`blinn_phong`: energy-normalised Blinn-Phong")
    kd: Reflectance = Field(default=(0.5, 0.5, 0.5), description="diffuse reflectance, or a texture")
    ks: Albedo = Field(default=(0.04, 0.04, 0.04), description="specular reflectance, linear RGB; kd + ks <= 1 per channel")
    exponent: float = Field(default=64.0, ge=1.0, le=100000.0, description="Blinn-Phong shininess")
    two_sided: bool = Field(default=True, description="shade the back face as the front; false: the back face is black")

    @model_validator(mode="after")
    def _energy(self) -> BlinnPhong:
        if not isinstance(self.kd, tuple):
            return self  # a texture is clamped to 1 - ks
        for i in range(3):
            if self.kd[i] + self.ks[i] > 1.0 + 1e-6:
                raise ValueError(f"ks: kd + ks must be <= 1 in every channel (channel {i} is {self.kd[i] + self.ks[i]:.3g})")
        return self

    def textures(self) -> dict[str, Texture]:
        return {} if isinstance(self.kd, tuple) else {"kd": self.kd}


class Phong(SurfaceMaps):
    type: Literal["phong"] = Field(default="phong", description="`phong`: energy-normalised Phong, (R·wi)^n about the mirror direction")
    kd: Albedo = Field(default=(0.5, 0.5, 0.5), description="diffuse reflectance, linear RGB")
    ks: Albedo = Field(default=(0.04, 0.04, 0.04), description="specular reflectance, linear RGB; kd + ks <= 1 per channel")
    exponent: float = Field(default=64.0, ge=1.0, le=100000.0, description="Phong shininess n of (R·wi)^n")
    ambient: RGB = Field(
        default=(0.0, 0.0, 0.0),
        description="classic ambient term k_a·I_a (linear RGB, >= 0), added as constant emission wherever a path scatters "
        "off the surface: non-physical, for matching classic renders",
    )
    two_sided: bool = Field(default=True, description="shade the back face as the front; false: the back face is black")

    @model_validator(mode="after")
    def _energy(self) -> Phong:
        for i in range(3):
            if self.kd[i] + self.ks[i] > 1.0 + 1e-6:
                raise ValueError(f"ks: kd + ks must be <= 1 in every channel (channel {i} is {self.kd[i] + self.ks[i]:.3g})")
        return self


# clfarm's smooth metals have always reflected on both sides; Mitsuba's conductor is one-sided
# (its back face is black unless wrapped in twosided), which the importer keeps with false.
SMOOTH_METAL_SIDES = "reflect on both sides (the default); false: the back face is black, as Mitsuba's conductor without twosided"


class Mirror(SurfaceMaps):
    type: Literal["mirror"] = Field(default="mirror", description="`mirror`: ideal specular reflection")
    reflectance: Albedo = Field(default=(1.0, 1.0, 1.0), description="linear-RGB factor on the reflected light")
    two_sided: bool = Field(default=True, description=SMOOTH_METAL_SIDES)


class Conductor(SurfaceMaps):
    type: Literal["conductor"] = Field(default="conductor", description="`conductor`: a smooth metal (Fresnel reflectance)")
    # Default: gold at the RGB primaries' wavelengths (the values Mitsuba's "Au" reduces to).
    eta: RGB = Field(default=(0.143119, 0.374957, 1.44248), description="real part of the complex index of refraction, per RGB channel")
    k: RGB = Field(default=(3.98316, 2.38572, 1.60322), description="imaginary part (absorption) of the complex index, per RGB channel")
    tint: Albedo = Field(default=(1.0, 1.0, 1.0), description="linear-RGB factor on the Fresnel reflectance")
    two_sided: bool = Field(default=True, description=SMOOTH_METAL_SIDES)

    @model_validator(mode="after")
    def _positive_eta(self) -> Conductor:
        if min(self.eta) <= 0.0:
            raise ValueError("eta: must be > 0 in every channel")
        return self


class Dielectric(SurfaceMaps):
    type: Literal["dielectric"] = Field(
        default="dielectric", description="`dielectric`: smooth glass (Fresnel reflection and Snell refraction)"
    )
    ior: float = Field(default=1.5, gt=1.0, le=10.0, description="interior index of refraction (exterior is 1)")
    tint: Albedo = Field(default=(1.0, 1.0, 1.0), description="scales reflection and transmission")


ALPHA_MIN = 1e-4  # kernels/bsdfs/microfacet.cl: GGX_ALPHA_MIN
ALPHA_DEFAULT = 0.1  # Mitsuba's default alpha


class MicrofacetRoughness(SurfaceMaps):
    """The roughness fields of the microfacet materials: one of roughness, alpha, alpha_u + alpha_v (or a texture),
    and the distribution (GGX or Beckmann) they parameterise."""

    distribution: Literal["ggx", "beckmann"] = Field(
        default="ggx",
        description="the microfacet distribution: `ggx` (Trowbridge-Reitz, long tails) or `beckmann` (Gaussian slopes; "
        "Mitsuba 3's default, with Mitsuba's rational approximation of its Smith shadowing); the alphas mean the same for both",
    )

    roughness: float | tuple[float, float] | None = Field(
        default=None,
        description="perceptual roughness r in [0.01, 1], alpha = r^2; [u, v]: anisotropic (u along the surface's uv "
        "tangent where it has one: meshes, rectangles, spheres). "
        "Give this, `alpha` or `alpha_u`/`alpha_v`; none: alpha = 0.1 (Mitsuba's default)",
    )
    alpha: float | None = Field(
        default=None, ge=ALPHA_MIN, le=1.0, description="the distribution's alpha itself (Mitsuba's `alpha`), isotropic"
    )
    alpha_u: float | None = Field(default=None, ge=ALPHA_MIN, le=1.0, description="alpha along the tangent (with `alpha_v`)")
    alpha_v: float | None = Field(default=None, ge=ALPHA_MIN, le=1.0, description="alpha along the bitangent (with `alpha_u`)")
    roughness_texture: Texture | None = Field(
        default=None,
        description="perceptual roughness r per point, in the texture's first channel (linear data), alpha = r^2 "
        "(isotropic, clamped to [0.01, 1]); instead of roughness, alpha and alpha_u/alpha_v",
    )

    @field_validator("roughness")
    @classmethod
    def _roughness_range(cls, v):
        for i, r in enumerate((v,) if isinstance(v, float) else (v or ())):
            where = "" if isinstance(v, float) else f"[{i}]: "
            if not r * r >= ALPHA_MIN or r > 1.0:
                raise ValueError(f"{where}must be in [0.01, 1] (alpha = roughness^2 >= 1e-4: a smooth surface is the smooth material)")
        return v

    @model_validator(mode="after")
    def _one_roughness(self):
        given = [n for n in ("roughness", "alpha") if getattr(self, n) is not None]
        if (self.alpha_u is None) != (self.alpha_v is None):
            raise ValueError("alpha_u: alpha_u and alpha_v go together")
        if self.alpha_u is not None:
            given.append("alpha_u")
        if self.roughness_texture is not None:
            given.append("roughness_texture")
        if len(given) > 1:
            raise ValueError(f"{given[1]}: give one of roughness, alpha, alpha_u/alpha_v, roughness_texture (got {', '.join(given)})")
        return self

    def is_anisotropic(self) -> bool:
        ax, ay = self.alphas()
        return self.roughness_texture is None and ax != ay

    def alphas(self) -> tuple[float, float]:
        """(alpha_u, alpha_v) of the distribution."""
        if isinstance(self.roughness, float):
            return self.roughness**2, self.roughness**2
        if self.roughness is not None:
            return self.roughness[0] ** 2, self.roughness[1] ** 2
        if self.alpha is not None:
            return self.alpha, self.alpha
        if self.alpha_u is not None and self.alpha_v is not None:
            return self.alpha_u, self.alpha_v
        return ALPHA_DEFAULT, ALPHA_DEFAULT


class RoughConductor(MicrofacetRoughness):
    type: Literal["rough_conductor"] = Field(
        default="rough_conductor", description="`rough_conductor`: a microfacet metal (Mitsuba's roughconductor)"
    )
    material: str | None = Field(
        default=None, description="a named metal's complex index (Mitsuba 3's presets: Au, Ag, Cu, Al, Cr, ...); the default is Au"
    )
    eta: RGB | None = Field(default=None, description="real part of the complex index per RGB channel (with `k`), instead of `material`")
    k: RGB | None = Field(default=None, description="imaginary part (absorption) of the complex index per RGB channel (with `eta`)")
    base_color: Albedo | None = Field(
        default=None,
        description="instead of an index: the reflectance at normal incidence F0, with the F82-tint Fresnel "
        "F(mu) = Schlick(F0, mu) - a mu (1 - mu)^6 (Hoffman 2023, OpenPBR's metal)",
    )
    f82_tint: Albedo = Field(
        default=(1.0, 1.0, 1.0),
        description="with `base_color`: the reflectance at mu = 1/7 (about 82 degrees) relative to Schlick's; 1 is plain Schlick",
    )
    specular_reflectance: Albedo = Field(default=(1.0, 1.0, 1.0), description="linear-RGB factor on the Fresnel reflectance")

    @model_validator(mode="after")
    def _one_fresnel(self) -> RoughConductor:
        if (self.eta is None) != (self.k is None):
            raise ValueError("eta: eta and k go together")
        given = [n for n, v in (("material", self.material), ("eta", self.eta), ("base_color", self.base_color)) if v is not None]
        if len(given) > 1:
            raise ValueError(f"{given[1]}: give one of material, eta/k, base_color (got {', '.join(given)})")
        if self.material is not None:
            try:
                conductor_preset(self.material)
            except KeyError:
                raise ValueError(f"material: unknown conductor {self.material!r} (one of {', '.join(names())})") from None
        if self.eta is not None and min(self.eta) <= 0.0:
            raise ValueError("eta: must be > 0 in every channel")
        if self.base_color is None and self.f82_tint != (1.0, 1.0, 1.0):
            raise ValueError("f82_tint: applies only with base_color")
        return self

    def index(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(eta, k) of the index modes (not with base_color)."""
        if self.eta is not None and self.k is not None:
            return self.eta, self.k
        return conductor_preset(self.material or "Au")


def _ior_pair(ior: float | None, int_ior: float | None, ext_ior: float | None) -> float:
    """eta = interior / exterior index; raises naming the field."""
    if ior is not None and (int_ior is not None or ext_ior is not None):
        raise ValueError("ior: give ior, or int_ior and ext_ior")
    if ior is not None:
        return ior
    eta = (1.5 if int_ior is None else int_ior) / (1.0 if ext_ior is None else ext_ior)
    if abs(eta - 1.0) < 1e-4:
        raise ValueError("int_ior: must differ from ext_ior (an index-matched surface is invisible)")
    return eta


class RoughDielectric(MicrofacetRoughness):
    type: Literal["rough_dielectric"] = Field(
        default="rough_dielectric", description="`rough_dielectric`: rough glass, reflection and refraction (Walter et al. 2007)"
    )
    ior: float | None = Field(default=None, gt=1.0, le=10.0, description="interior index of refraction, exterior 1 (default 1.5)")
    int_ior: float | None = Field(default=None, ge=1.0, le=10.0, description="interior index (Mitsuba's int_ior), instead of `ior`")
    ext_ior: float | None = Field(default=None, ge=1.0, le=10.0, description="exterior index (Mitsuba's ext_ior; default 1)")
    specular_reflectance: Albedo = Field(default=(1.0, 1.0, 1.0), description="linear-RGB factor on the reflected light")
    specular_transmittance: Albedo = Field(default=(1.0, 1.0, 1.0), description="linear-RGB factor on the refracted light")

    @model_validator(mode="after")
    def _eta(self) -> RoughDielectric:
        self.eta()
        return self

    def eta(self) -> float:
        """interior / exterior index."""
        return _ior_pair(self.ior, self.int_ior, self.ext_ior)


class ThinDielectric(SurfaceMaps):
    type: Literal["thin_dielectric"] = Field(
        default="thin_dielectric",
        description="`thin_dielectric`: a smooth pane of negligible thickness (a window); reflects or passes straight through",
    )
    ior: float | None = Field(default=None, gt=1.0, le=10.0, description="the pane's index of refraction, exterior 1 (default 1.5)")
    int_ior: float | None = Field(default=None, ge=1.0, le=10.0, description="the pane's index (Mitsuba's int_ior), instead of `ior`")
    ext_ior: float | None = Field(default=None, ge=1.0, le=10.0, description="the surrounding index (Mitsuba's ext_ior; default 1)")
    specular_reflectance: Albedo = Field(default=(1.0, 1.0, 1.0), description="linear-RGB factor on the reflected light")
    specular_transmittance: Albedo = Field(default=(1.0, 1.0, 1.0), description="linear-RGB factor on the transmitted light")

    @model_validator(mode="after")
    def _eta(self) -> ThinDielectric:
        self.eta()
        return self

    def eta(self) -> float:
        """pane / surrounding index."""
        return _ior_pair(self.ior, self.int_ior, self.ext_ior)


class PlasticCoat(SurfaceMaps):
    """What plastic and rough_plastic share: a Lambertian base under a dielectric coat."""

    diffuse_reflectance: Reflectance = Field(default=(0.5, 0.5, 0.5), description="linear-RGB albedo of the base, or a texture")
    specular_reflectance: Albedo = Field(
        default=(1.0, 1.0, 1.0), description="linear-RGB factor on the coat's reflection (1 for a physical coat)"
    )
    ior: float | None = Field(default=None, gt=1.0, le=10.0, description="the coat's index of refraction, exterior 1 (default 1.49)")
    int_ior: float | None = Field(default=None, ge=1.0, le=10.0, description="the coat's index (Mitsuba's int_ior), instead of `ior`")
    ext_ior: float | None = Field(default=None, ge=1.0, le=10.0, description="the exterior index (Mitsuba's ext_ior; default 1)")
    nonlinear: bool = Field(
        default=False,
        description="true: the base-coat interreflections as the physical series rho / (1 - R_int rho) (saturates colours; "
        "per texel for a texture); false (Mitsuba's default): rho / (1 - R_int), linear in the albedo (R_int: the coat's "
        "reflectance of diffuse light from inside)",
    )

    @model_validator(mode="after")
    def _eta(self) -> PlasticCoat:
        self.eta()
        return self

    def eta(self) -> float:
        """coat / exterior index (Mitsuba's default 1.49 / 1.000277 is 1.49 here: the exterior is vacuum)."""
        return _coat_eta(self.ior, self.int_ior, self.ext_ior)

    def textures(self) -> dict[str, Texture]:
        return {} if isinstance(self.diffuse_reflectance, tuple) else {"diffuse_reflectance": self.diffuse_reflectance}


class RoughPlastic(MicrofacetRoughness, PlasticCoat):
    type: Literal["rough_plastic"] = Field(
        default="rough_plastic",
        description="`rough_plastic`: a Lambertian base under a rough dielectric coat, Mitsuba 3's roughplastic: the base is lit "
        "through the rough coat's transmittance, tabulated over the angle, and its interreflections take the coat's internal "
        "reflectance (with a roughness_texture: the smooth coat's Fresnel transmittance and diffuse reflectance; anisotropic: "
        "the coat's table is the isotropic one of alpha sqrt(alpha_u alpha_v))",
    )


def _coat_eta(ior: float | None, int_ior: float | None, ext_ior: float | None) -> float:
    """A plastic coat's index over the exterior's: the default coat is 1.49 (polypropylene, Mitsuba's)."""
    if ior is None and int_ior is None:
        return 1.49 / (1.0 if ext_ior is None else ext_ior)
    return _ior_pair(ior, int_ior, ext_ior)


class Plastic(PlasticCoat):
    type: Literal["plastic"] = Field(
        default="plastic",
        description="`plastic`: a Lambertian base under a smooth dielectric coat (Mitsuba 3's plastic): the coat's Fresnel "
        "reflection (a delta lobe) plus the base seen through the coat; one-sided (wrap it in two_sided)",
    )


class GltfPbr(SurfaceMaps):
    type: Literal["gltf_pbr"] = Field(
        default="gltf_pbr",
        description="`gltf_pbr`: glTF 2.0's metallic-roughness BRDF (specification appendix B: Schlick Fresnel, F0 = 0.04 "
        "for dielectrics, GGX with alpha = roughness^2 and the separable Smith G)",
    )
    base_color: Albedo = Field(default=(1.0, 1.0, 1.0), description="glTF baseColorFactor (linear RGB)")
    metallic: float = Field(default=1.0, ge=0.0, le=1.0, description="glTF metallicFactor: 0 dielectric, 1 metal")
    roughness: float = Field(
        default=1.0, ge=0.01, le=1.0, description="glTF roughnessFactor r, GGX alpha = r^2 (>= 0.01: no smooth limit here)"
    )
    base_color_texture: Texture | None = Field(
        default=None, description="glTF baseColorTexture: multiplies `base_color` (a colour texture: sRGB for 8-bit images)"
    )
    metallic_roughness_texture: Texture | None = Field(
        default=None,
        description="glTF metallicRoughnessTexture (linear data): its G channel multiplies `roughness`, its B channel `metallic`",
    )


Reflective = Annotated[
    Diffuse | BlinnPhong | Mirror | Conductor | RoughConductor | RoughPlastic | Plastic | GltfPbr, Field(discriminator="type")
]
"""The materials a two_sided wrapper takes (on either face): the ones that only reflect."""


class TwoSided(ContractModel):
    type: Literal["two_sided"] = Field(
        default="two_sided",
        description="`two_sided`: shades its `bsdf`'s back face as the front, or the back face with `back` (Mitsuba's "
        "twosided with two BSDFs)",
    )
    bsdf: Reflective = Field(
        description="the material to wrap (one that only reflects: diffuse, blinn_phong, mirror, conductor, rough_conductor, "
        "rough_plastic, plastic or gltf_pbr), shaded on both faces, or on the front face where `back` is set"
    )
    back: Reflective | None = Field(
        default=None,
        description="the back face's material, shaded there as if it were its front (the shading frame turned to the "
        "viewer); none: `bsdf` on both faces. No opacity: the cut-out is `bsdf`'s",
    )

    @model_validator(mode="after")
    def _back_takes_no_opacity(self):
        if self.back is not None and self.back.opacity is not None:
            raise ValueError("back.opacity: a cut-out is the front material's (set bsdf.opacity)")
        return self


NEW_TYPES = ("rough_conductor", "rough_dielectric", "thin_dielectric", "rough_plastic", "plastic", "gltf_pbr", "two_sided", "phong")
"""The microfacet-era types (phase 2): the photon and volume integrators refuse them (scene.py)."""

Material = Annotated[
    Diffuse
    | BlinnPhong
    | Phong
    | Mirror
    | Conductor
    | Dielectric
    | RoughConductor
    | RoughDielectric
    | ThinDielectric
    | RoughPlastic
    | Plastic
    | GltfPbr
    | TwoSided,
    Field(discriminator="type"),
]
