"""The rough coat's transmittance table and internal reflectance of a rough plastic, as Mitsuba 3's roughplastic tabulates them.

A rough plastic (kernels/bsdfs/rough_plastic.cl) lights its Lambertian base through its rough
dielectric coat. Mitsuba 3's ``roughplastic`` (src/bsdfs/roughplastic.cpp with
include/mitsuba/render/microfacet.h: eval_transmittance, eval_reflectance) precomputes, for its
one scalar alpha and eta, and so does this module, the same way:

* the external transmittance t(μ): the fraction of light arriving at cos θ = μ that the
  rough interface refracts into the coat, single scattering, with the transmitted ray's
  Smith masking: t(μ) = ∫∫_{[0,1]²} G1(wt(m), m) (1 − F(wi·m; η)) du, where m is the
  visible normal drawn from u for wi = (√(1 − μ²), 0, μ) and wt is wi refracted through m
  (0 where wt does not cross to the other side). Tabulated at μ_k = max(1e-6, k / 63),
  k = 0..63 (MI_ROUGH_TRANSMITTANCE_RES = 64); the kernel interpolates it linearly (Mitsuba's
  lerp_gather);
* the internal reflectance R_int: the diffuse light inside the coat that the coat reflects
  back down, 2 mean_k(r(μ_k; 1/η) μ_k) over the same 64 cosines (Mitsuba's rule, the mean, not
  a quadrature of 2 ∫ r μ dμ), with r(μ; η) = ∫∫ G1(wr(m), m) F(wi·m; η) du the rough
  interface's directional reflectance (wr: wi reflected about m, 0 below the surface).

Both integrals use Mitsuba's quadrature: an n × n Gauss-Legendre grid on the unit square of
visible-normal samples, n = 32 where η > 1 and 128 where η < 1 (total internal reflection's
edge). The distribution is GGX or Beckmann (Mitsuba's default), with Mitsuba's visible-normal
sampling (Heitz & d'Eon 2014; Beckmann by its numerical inversion) and its Smith G1 (for
Beckmann its rational approximation). Computed in float64 where Mitsuba computes in float32,
so the two agree to ~1e-6. Cached per (distribution, alpha, eta): scenes repeat materials.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

RES = 64  # the table's cosines (Mitsuba's MI_ROUGH_TRANSMITTANCE_RES)
DISTRIBUTIONS = ("ggx", "beckmann")
ALPHA_MIN = 1e-4  # Mitsuba clamps alpha to this (MicrofacetDistribution::configure)


@dataclass(frozen=True)
class RoughCoat:
    """A rough plastic's coat: its transmittance table t(k / 63) (RES floats) and internal reflectance."""

    table: np.ndarray
    internal_reflectance: float


# -- the microfacet distribution, as Mitsuba's (isotropic) ------------------------------------------
def microfacet_D(distribution: str, m: np.ndarray, alpha: float) -> np.ndarray:
    """D(m) of unit normals m (..., 3)."""
    c2 = m[..., 2] ** 2
    if distribution == "beckmann":
        t2 = (m[..., 0] ** 2 + m[..., 1] ** 2) / np.maximum(c2, 1e-300)
        d = np.exp(-t2 / alpha**2) / (np.pi * alpha**2 * np.maximum(c2, 1e-300) ** 2)
    else:
        d = 1.0 / (np.pi * alpha**2 * ((m[..., 0] ** 2 + m[..., 1] ** 2) / alpha**2 + c2) ** 2)
    return np.where(d * m[..., 2] > 1e-20, d, 0.0)


def smith_G1(distribution: str, v: np.ndarray, m: np.ndarray, alpha: float) -> np.ndarray:
    """Smith's G1(v, m), 0 where v sees the back of m (v may lie below the surface: tan² θ is even)."""
    xy = alpha**2 * (v[..., 0] ** 2 + v[..., 1] ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        t2 = xy / v[..., 2] ** 2
        if distribution == "beckmann":
            a = 1.0 / np.sqrt(t2)
            g = np.where(a >= 1.6, 1.0, (3.535 * a + 2.181 * a * a) / (1.0 + 2.276 * a + 2.577 * a * a))
        else:
            g = 2.0 / (1.0 + np.sqrt(1.0 + t2))
    g = np.where(xy == 0.0, 1.0, g)
    return np.where(np.sum(v * m, -1) * v[..., 2] <= 0.0, 0.0, g)


def _concentric_disk(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, y = 2.0 * u[..., 0] - 1.0, 2.0 * u[..., 1] - 1.0
    q13 = np.abs(x) < np.abs(y)
    r, rp = np.where(q13, y, x), np.where(q13, x, y)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = 0.25 * np.pi * rp / r
    phi = np.where(q13, 0.5 * np.pi - phi, phi)
    phi = np.where((x == 0.0) & (y == 0.0), 0.0, phi)
    return r * np.cos(phi), r * np.sin(phi)


def _visible_slopes(distribution: str, cos_i: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The slopes of a visible normal of the alpha = 1 distribution seen at cos θ = cos_i (Mitsuba's sample_visible_11)."""
    if distribution == "beckmann":
        # scipy (~0.2 s of imports) only for a Beckmann coat: a render of any other scene never loads it
        from scipy import special

        tan_i = np.sqrt(np.clip(1.0 - cos_i**2, 0.0, None)) / cos_i
        with np.errstate(divide="ignore"):
            cot_i = 1.0 / tan_i  # inf at normal incidence: erf(inf) = 1 and exp(-inf) = 0, as in float32
        maxval = special.erf(cot_i)
        u = np.clip(u, 1e-6, 1.0 - 1e-6)
        ux = u[..., 0]
        x = maxval - (maxval + 1.0) * special.erf(np.sqrt(-np.log(ux)))
        ux = ux * (1.0 + maxval + tan_i * np.exp(-(cot_i**2)) / np.sqrt(np.pi))
        for _ in range(3):  # Newton on the erf-domain CDF, as Mitsuba (three steps)
            slope = special.erfinv(x)
            value = 1.0 + x + tan_i * np.exp(-(slope**2)) / np.sqrt(np.pi) - ux
            x = x - value / (1.0 - slope * tan_i)
        return special.erfinv(x), special.erfinv(2.0 * u[..., 1] - 1.0)
    px, py = _concentric_disk(u)
    s = 0.5 * (1.0 + cos_i)
    py = (1.0 - s) * np.sqrt(np.clip(1.0 - px**2, 0.0, None)) + s * py
    z = np.sqrt(np.clip(1.0 - px**2 - py**2, 0.0, None))
    sin_i = np.sqrt(np.clip(1.0 - cos_i**2, 0.0, None))
    norm = 1.0 / (sin_i * py + cos_i * z)
    return (cos_i * py - sin_i * z) * norm, px * norm


def sample_visible_normal(distribution: str, wi: np.ndarray, u: np.ndarray, alpha: float) -> np.ndarray:
    """Mitsuba's visible-normal sample m (..., 3) of wi (..., 3) for u (..., 2) in [0, 1)²."""
    wp = np.stack([alpha * wi[..., 0], alpha * wi[..., 1], wi[..., 2]], -1)
    wp = wp / np.linalg.norm(wp, axis=-1, keepdims=True)
    s2 = wp[..., 0] ** 2 + wp[..., 1] ** 2
    flat = s2 <= 4.0 * np.finfo(np.float32).eps  # Mitsuba's Frame3f::sincos_phi: (cos, sin) = (1, 0) at the pole
    inv = 1.0 / np.sqrt(np.where(flat, 1.0, s2))
    cos_phi = np.where(flat, 1.0, np.clip(wp[..., 0] * inv, -1.0, 1.0))
    sin_phi = np.where(flat, 0.0, np.clip(wp[..., 1] * inv, -1.0, 1.0))
    sx, sy = _visible_slopes(distribution, wp[..., 2], u)
    mx, my = (cos_phi * sx - sin_phi * sy) * alpha, (sin_phi * sx + cos_phi * sy) * alpha
    m = np.stack([-mx, -my, np.ones_like(mx)], -1)
    return m / np.linalg.norm(m, axis=-1, keepdims=True)


def fresnel(cos_i: np.ndarray, eta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mitsuba's fresnel(): (F, cos θt signed to the far side, eta_ti) of an interface of relative index eta."""
    outside = cos_i >= 0.0
    eta_it = np.where(outside, eta, 1.0 / eta)
    eta_ti = 1.0 / eta_it
    ct2 = 1.0 - (1.0 - cos_i**2) * eta_ti**2
    ci, ct = np.abs(cos_i), np.sqrt(np.clip(ct2, 0.0, None))
    a_s = (ci - eta_it * ct) / (ci + eta_it * ct)
    a_p = (ct - eta_it * ci) / (ct + eta_it * ci)
    f = 0.5 * (a_s**2 + a_p**2)
    f = np.where(ci == 0.0, 1.0, f)
    return f, np.where(cos_i >= 0.0, -ct, ct), eta_ti


# -- the coat's integrals ----------------------------------------------------------------------
def _grid(eta: float) -> tuple[np.ndarray, np.ndarray]:
    """Mitsuba's quadrature of the unit square: Gauss-Legendre n × n (n = 32 for eta > 1, else 128); nodes (N, 2), weights (N,)."""
    x, w = np.polynomial.legendre.leggauss(32 if eta > 1.0 else 128)
    gx, gy = np.meshgrid(x, x)
    wx, wy = np.meshgrid(w, w)
    return np.stack([gx.ravel(), gy.ravel()], -1) * 0.5 + 0.5, (wx * wy).ravel() * 0.25


def cosines() -> np.ndarray:
    """The table's cosines μ_k = max(1e-6, k / (RES − 1))."""
    return np.maximum(1e-6, np.linspace(0.0, 1.0, RES))


def _incident(mu: np.ndarray) -> np.ndarray:
    return np.stack([np.sqrt(1.0 - mu**2), np.zeros_like(mu), mu], -1)[:, None, :]


def _quadrature_normals(distribution: str, mu: np.ndarray, alpha: float, eta: float):
    """(wi, m, wi·m, weights): the incident directions at the cosines mu and, for each, the visible normals at the
    quadrature grid's nodes (Mitsuba's eval_reflectance / eval_transmittance sample the normals so)."""
    nodes, weights = _grid(eta)
    wi = _incident(np.asarray(mu, np.float64))
    m = sample_visible_normal(distribution, np.broadcast_to(wi, (len(mu), len(nodes), 3)), nodes[None], alpha)
    return wi, m, np.sum(wi * m, -1), weights


def rough_reflectance(distribution: str, mu: np.ndarray, alpha: float, eta: float) -> np.ndarray:
    """r(μ): the rough interface's single-scattering directional reflectance at the cosines mu (Mitsuba's eval_reflectance)."""
    alpha = max(alpha, ALPHA_MIN)
    wi, m, c, weights = _quadrature_normals(distribution, mu, alpha, eta)
    wo = 2.0 * c[..., None] * m - wi
    f, _, _ = fresnel(c, eta)
    g = smith_G1(distribution, wo, m, alpha) * f
    g = np.where((wo[..., 2] <= 0.0) | (wi[..., 2] <= 0.0), 0.0, g)
    return g @ weights


def rough_transmittance(distribution: str, mu: np.ndarray, alpha: float, eta: float) -> np.ndarray:
    """t(μ): the rough interface's single-scattering directional transmittance at the cosines mu (Mitsuba's eval_transmittance)."""
    alpha = max(alpha, ALPHA_MIN)
    wi, m, c, weights = _quadrature_normals(distribution, mu, alpha, eta)
    f, cos_t, eta_ti = fresnel(c, eta)
    wt = m * (c * eta_ti + cos_t)[..., None] - wi * eta_ti[..., None]
    g = smith_G1(distribution, wt, m, alpha) * (1.0 - f)
    g = np.where(wt[..., 2] * wi[..., 2] >= 0.0, 0.0, g)
    return g @ weights


@functools.lru_cache(maxsize=256)
def rough_coat(distribution: str, alpha: float, eta: float) -> RoughCoat:
    """The coat of a rough plastic of this distribution ("ggx" | "beckmann"), scalar alpha and eta = n_coat / n_outside."""
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"distribution: must be one of {DISTRIBUTIONS}, got {distribution!r}")
    if not (alpha > 0.0 and eta > 0.0 and eta != 1.0):
        raise ValueError(f"alpha and eta: need alpha > 0 and eta > 0, eta != 1 (got alpha {alpha}, eta {eta})")
    mu = cosines()
    table = rough_transmittance(distribution, mu, alpha, eta)
    internal = 2.0 * float(np.mean(rough_reflectance(distribution, mu, alpha, 1.0 / eta) * mu))
    table.setflags(write=False)
    return RoughCoat(table, internal)


def lerp_table(table: np.ndarray, cos: np.ndarray) -> np.ndarray:
    """The table at cos in [0, 1], linearly interpolated as the kernel does (Mitsuba's lerp_gather)."""
    x = np.asarray(cos, np.float64) * (RES - 1)
    i = np.minimum(x.astype(np.int64), RES - 2)
    w = x - i
    return (1.0 - w) * table[i] + w * table[i + 1]


def rough_plastic_coat(m) -> RoughCoat | None:
    """The coat of a rough_plastic material (service/scene/materials.py: RoughPlastic), or None
    where it has a roughness_texture: the alpha then varies over the surface, and the kernel
    lights the base through the smooth coat's 1 − F instead (Mitsuba's roughplastic takes a
    scalar alpha only). An anisotropic coat (Mitsuba's roughplastic refuses one) is tabulated
    as the isotropic coat of alpha √(alpha_u alpha_v): an approximation, its specular lobe
    stays anisotropic."""
    if getattr(m, "roughness_texture", None) is not None:
        return None
    au, av = m.alphas()
    return rough_coat(getattr(m, "distribution", "ggx"), float(np.sqrt(au * av)), float(m.eta()))
