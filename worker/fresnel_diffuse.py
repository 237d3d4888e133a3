"""The diffuse Fresnel reflectance of a smooth dielectric interface, for the rough plastic's coat.

F_dr(eta) = ∫ F(cos θ; eta) 2 cos θ d(cos θ) over [0, 1]: the fraction of
uniformly diffuse (cosine-distributed) light that the interface reflects, with
eta = n_t / n_i from the side the light arrives on. The plastic's base sees its
coat from inside, so kernels/bsdfs/rough_plastic.cl takes F_dr(1 / eta) as
``fdr_int`` (Mitsuba's plastic's ``m_fdr_int``) where its coat has no table (a
roughness_texture; a scalar alpha's coat takes worker/rough_coat_transmittance.py's
internal reflectance instead). Computed once per material on the host by
Gauss-Legendre quadrature, split at the critical angle where total internal
reflection makes F = 1; the substitution μ = μc + (1 − μc) s² takes out the
square-root edge of F at the critical angle (float64, accurate to ~1e-12).
"""

from __future__ import annotations

import numpy as np


def fresnel_dielectric(cos_i: np.ndarray, eta: float) -> np.ndarray:
    """Unpolarised Fresnel reflectance; cos_i > 0 on the incident side, eta = n_t / n_i; 1 beyond the critical angle."""
    cos_i = np.asarray(cos_i, np.float64)
    sin2_t = (1.0 - cos_i**2) / eta**2
    cos_t = np.sqrt(np.clip(1.0 - sin2_t, 0.0, None))
    rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    return np.where(sin2_t >= 1.0, 1.0, 0.5 * (rs**2 + rp**2))


def diffuse_fresnel_reflectance(eta: float, order: int = 64) -> float:
    """F_dr(eta) = 2 ∫_0^1 F(μ; eta) μ dμ; eta = n_t / n_i (> 0)."""
    if not eta > 0.0:
        raise ValueError(f"eta: must be > 0, got {eta}")
    x, w = np.polynomial.legendre.leggauss(order)
    # below the critical cosine (eta < 1 only) F = 1 exactly: integrate the rest by quadrature
    mu_c = np.sqrt(max(0.0, 1.0 - eta**2)) if eta < 1.0 else 0.0
    s = 0.5 * x + 0.5  # s in [0, 1]
    mu = mu_c + (1.0 - mu_c) * s**2
    dmu = 2.0 * (1.0 - mu_c) * s
    part = 0.5 * np.sum(w * fresnel_dielectric(mu, eta) * 2.0 * mu * dmu)
    return float(mu_c**2 + part)
