// The GGX (Trowbridge-Reitz) microfacet distribution, isotropic and anisotropic,
// with Smith shadowing and sampling of the distribution of visible normals.
//
// In the local shading frame (normal +z, tangent +x, bitangent +y), for a unit
// microfacet normal h with h.z > 0 (Heitz 2014, "Understanding the Masking-
// Shadowing Function in Microfacet-Based BRDFs", eqs. 85-86; pbrt-v4 section 9.6
// "Roughness Using Microfacet Theory"):
//
//   D(h)      = 1 / (pi ax ay ((h.x/ax)^2 + (h.y/ay)^2 + h.z^2)^2)
//   Lambda(w) = (sqrt(1 + (ax^2 w.x^2 + ay^2 w.y^2) / w.z^2) - 1) / 2
//   G1(w)     = 1 / (1 + Lambda(w))
//   G2(wo,wi) = 1 / (1 + Lambda(wo) + Lambda(wi))      height-correlated (Heitz 2014 eq. 99)
//
// D is normalised over projected area: integral of D(h) h.z dh over the
// hemisphere = 1. Lambda depends on w.z only through w.z^2, so every function
// takes directions from either side of the surface.
//
// Roughness -> alpha. ax, ay are the distribution's own alpha (the raw alpha the
// contract also accepts); a perceptual roughness r maps to alpha = r^2 (glTF 2.0,
// Burley 2012 "Physically-Based Shading at Disney"): ggx_alpha_from_roughness.
// alpha is raised to GGX_ALPHA_MIN so that float32 D stays finite; a smooth
// surface is the delta material, never GGX with alpha -> 0.
//
// Visible normals (Heitz 2018, "Sampling the GGX Distribution of Visible Normals",
// JCGT 7(4), listing 1): ggx_sample_visible(wo, u) draws h with density
//   D_wo(h) = G1(wo) max(0, wo.h) D(h) / wo.z          (ggx_visible_pdf)
// for wo.z > 0; callers with wo below the surface flip it first.
//
// Lane-generic (core/lanes.cl).
#ifndef BSDFS_MICROFACET_CL
#define BSDFS_MICROFACET_CL

#include "core/lanes.cl"

#define GGX_ALPHA_MIN 1.0e-4f

// alpha = roughness^2 (glTF / Disney), raised to GGX_ALPHA_MIN.
inline lf ggx_alpha_from_roughness(lf roughness) { return lf_max(roughness * roughness, LF(GGX_ALPHA_MIN)); }
// A raw alpha, raised to GGX_ALPHA_MIN.
inline lf ggx_alpha_clamp(lf alpha) { return lf_max(alpha, LF(GGX_ALPHA_MIN)); }

// D(h): zero below the surface.
inline lf ggx_D(lv3 h, lf ax, lf ay) {
    lf x = h.x / ax, y = h.y / ay;
    lf t = x * x + y * y + h.z * h.z;
    lf d = 1.0f / (PI_F * ax * ay * t * t);
    return h.z > 0.0f ? d : LF(0.0f);
}

// Smith's Lambda(w) for GGX: 1e30 (G1 = 0) at grazing w.z = 0 (finite for fast-math builds).
inline lf ggx_lambda(lv3 w, lf ax, lf ay) {
    lf z2 = w.z * w.z;
    lf a2t2 = (ax * ax * w.x * w.x + ay * ay * w.y * w.y) / z2;
    lf l = 0.5f * (lf_sqrt(1.0f + a2t2) - 1.0f);
    return z2 > 0.0f ? l : LF(1.0e30f);  // finite: G2 of two grazing directions stays 1/(1 + 2e30), not 1/inf
}

inline lf ggx_G1(lv3 w, lf ax, lf ay) { return 1.0f / (1.0f + ggx_lambda(w, ax, ay)); }

// Height-correlated masking-shadowing (Heitz 2014 eq. 99), for reflection and transmission alike.
inline lf ggx_G2(lv3 wo, lv3 wi, lf ax, lf ay) { return 1.0f / (1.0f + ggx_lambda(wo, ax, ay) + ggx_lambda(wi, ax, ay)); }

// The separable form G1(wo) G1(wi): what Mitsuba 3's microfacet plugins and the glTF 2.0
// specification's formula use (uncorrelated heights; a little darker than G2 at grazing angles).
inline lf ggx_G2_separable(lv3 wo, lv3 wi, lf ax, lf ay) { return ggx_G1(wo, ax, ay) * ggx_G1(wi, ax, ay); }

// Heitz 2018 listing 1: a visible normal for wo (wo.z > 0) from u in [0,1)^2.
inline lv3 ggx_sample_visible(lv3 wo, lv2 u, lf ax, lf ay) {
    // the view direction in the hemisphere configuration (the distribution stretched to alpha = 1)
    lv3 vh = v3_normalize(v3(ax * wo.x, ay * wo.y, wo.z));
    // an orthonormal basis (T1, T2, vh); T1 = z x vh normalised, or +x when vh = +z
    lf lensq = vh.x * vh.x + vh.y * vh.y;
    li flat = lensq > 0.0f;
    lf inv = flat ? lf_rsqrt(flat ? lensq : LF(1.0f)) : LF(0.0f);
    lv3 t1 = v3(flat ? -vh.y * inv : LF(1.0f), flat ? vh.x * inv : LF(0.0f), LF(0.0f));
    lv3 t2 = v3_cross(vh, t1);
    // a uniform point of the unit disk, its t2 coordinate warped onto the projected hemisphere
    lf r = lf_sqrt(u.x);
    lv2 sc = sincos_2pi(u.y);
    lf p1 = r * sc.y;
    lf p2 = r * sc.x;
    lf s = 0.5f * (1.0f + vh.z);
    p2 = (1.0f - s) * lf_safe_sqrt(1.0f - p1 * p1) + s * p2;
    // reprojected onto the hemisphere, then unstretched
    lv3 nh = v3_add(v3_add(v3_scale(t1, p1), v3_scale(t2, p2)), v3_scale(vh, lf_safe_sqrt(1.0f - p1 * p1 - p2 * p2)));
    return v3_normalize(v3(ax * nh.x, ay * nh.y, lf_max(nh.z, LF(0.0f))));
}

// D_wo(h) = G1(wo) max(0, wo.h) D(h) / wo.z, the density of ggx_sample_visible (wo.z > 0).
inline lf ggx_visible_pdf(lv3 wo, lv3 h, lf ax, lf ay) {
    lf woh = v3_dot(wo, h);
    lf p = ggx_G1(wo, ax, ay) * woh * ggx_D(h, ax, ay) / wo.z;
    return (woh > 0.0f) & (wo.z > 0.0f) ? p : LF(0.0f);
}

// Schlick's Fresnel approximation, F0 + (1 - F0)(1 - cos)^5 (Schlick 1994), per channel.
inline lf schlick_weight(lf cos_t) {
    lf m = lf_min(lf_max(1.0f - cos_t, LF(0.0f)), LF(1.0f));
    lf m2 = m * m;
    return m2 * m2 * m;
}
inline lv3 fresnel_schlick(lv3 f0, lf cos_t) {
    lf w = schlick_weight(cos_t);
    return v3(f0.x + (1.0f - f0.x) * w, f0.y + (1.0f - f0.y) * w, f0.z + (1.0f - f0.z) * w);
}

#endif
