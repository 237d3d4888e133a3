// The GGX (Trowbridge-Reitz) and Beckmann microfacet distributions, isotropic and
// anisotropic, with Smith shadowing and sampling of the distribution of visible normals.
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
// Beckmann (Walter et al. 2007, eqs. 25-27; the distribution of Mitsuba 3's rough
// plugins by default), the same conventions (h.z > 0, projected-area normalisation):
//
//   D(h)  = exp(-((h.x/ax)^2 + (h.y/ay)^2) / h.z^2) / (pi ax ay h.z^4)
//   G1(w) = 1 / (1 + Lambda(a)),  a = |w.z| / sqrt(ax^2 w.x^2 + ay^2 w.y^2),
//           Lambda(a) = (erf(a) - 1) / 2 + exp(-a^2) / (2 a sqrt(pi))      (exact)
//
// beckmann_G1 is NOT the exact form but Mitsuba 3's rational approximation
// (Walter et al. 2007 eq. 27: (3.535 a + 2.181 a^2) / (1 + 2.276 a + 2.577 a^2)
// for a < 1.6, else 1; < 0.35 % relative error), so that the same scene gives the
// same image in both renderers; D is cut to 0 where D h.z <= 1e-20, as Mitsuba's is.
// Visible normals: Jakob 2014, "An Improved Visible Normal Sampling Routine for the
// Beckmann Distribution" (the routine of Mitsuba 3): the slope distribution of
// the stretched view direction inverted by three Newton steps in the erf domain
// (core/erf.cl's float32 erf and erfinv), then rotated and unstretched.
// beckmann_visible_pdf is D_wo(h) with the approximate G1, as Mitsuba's pdf: it
// differs from the sampler's exact density by G1_exact / G1_approx (< 0.35 %).
//
// The rough BSDFs (rough_conductor, rough_dielectric, rough_plastic) take a mask
// `beckmann` (the record's MAT_FLAG_BECKMANN) and call the microfacet_* functions
// at the end of this file, which run GGX alone, with one branch, when no lane is
// Beckmann. gltf_pbr is GGX only (glTF 2.0 specifies it).
//
// Lane-generic (core/lanes.cl).
#ifndef BSDFS_MICROFACET_CL
#define BSDFS_MICROFACET_CL

#include "core/erf.cl"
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
    return ((woh > 0.0f) & (wo.z > 0.0f)) ? p : LF(0.0f);
}

// ---- Beckmann ----

// D(h): zero below the surface and where D h.z <= 1e-20 (Mitsuba's cut).
inline lf beckmann_D(lv3 h, lf ax, lf ay) {
    lf x = h.x / ax, y = h.y / ay;
    lf z2 = lf_max(h.z * h.z, LF(1.0e-12f));  // >= 1e-12: z2^2 stays a normal float; exp() is 0 long before
    lf d = lf_exp(-(x * x + y * y) / z2) / (PI_F * ax * ay * z2 * z2);
    return ((h.z > 0.0f) & (d * h.z > 1.0e-20f)) ? d : LF(0.0f);
}

// G1(w), Mitsuba 3's rational approximation (see the top of the file); 0 at grazing w.z = 0, 1 along the normal.
inline lf beckmann_G1(lv3 w, lf ax, lf ay) {
    lf xy = ax * ax * w.x * w.x + ay * ay * w.y * w.y;
    lf a = lf_abs(w.z) * lf_rsqrt(lf_max(xy, LF(1.0e-30f)));
    lf g = (3.535f * a + 2.181f * a * a) / (1.0f + 2.276f * a + 2.577f * a * a);
    return ((a >= 1.6f) | (xy <= 0.0f)) ? LF(1.0f) : g;
}

inline lf beckmann_G2_separable(lv3 wo, lv3 wi, lf ax, lf ay) { return beckmann_G1(wo, ax, ay) * beckmann_G1(wi, ax, ay); }

// Jakob 2014: a visible normal for wo (wo.z > 0) from u in [0,1)^2.
inline lv3 beckmann_sample_visible(lv3 wo, lv2 u, lf ax, lf ay) {
    // the view direction stretched to alpha = 1, its azimuth and its tangent
    lv3 s = v3_normalize(v3(ax * wo.x, ay * wo.y, wo.z));
    lf sxy2 = s.x * s.x + s.y * s.y;
    li tilted = sxy2 > 0.0f;
    lf inv = tilted ? lf_rsqrt(tilted ? sxy2 : LF(1.0f)) : LF(0.0f);
    lf cos_phi = tilted ? s.x * inv : LF(1.0f), sin_phi = s.y * inv;
    lf sin_t = lf_sqrt(sxy2);
    lf tan_t = sin_t / s.z;
    lf cot_t = s.z / lf_max(sin_t, LF(1.0e-7f));  // at normal incidence a large cotangent: erf = 1, exp = 0
    // The slope x_m of the alpha = 1 distribution seen from theta has the CDF
    //   C(x_m) = (1 + erf(x_m) + tan_t exp(-x_m^2) / sqrt(pi)) / (1 + erf(cot_t) + tan_t exp(-cot_t^2) / sqrt(pi)),
    // solved for u.x by Newton in the erf domain x = erf(x_m) (where C is smoother),
    // starting from the exact solution at theta = pi/2 mapped into [-1, erf(cot_t)].
    lf u1 = lf_min(lf_max(u.x, LF(1.0e-6f)), LF(1.0f - 1.0e-6f));
    lf u2 = lf_min(lf_max(u.y, LF(1.0e-6f)), LF(1.0f - 1.0e-6f));
    lf top = lf_erf(cot_t);
    lf x = top - (top + 1.0f) * lf_erf(lf_sqrt(-lf_log(u1)));
    lf target = u1 * (1.0f + top + INV_SQRT_PI_F * tan_t * lf_exp(-cot_t * cot_t));
    for (int i = 0; i < 3; ++i) {
        lf xm = lf_erfinv(x);
        lf c = 1.0f + x + INV_SQRT_PI_F * tan_t * lf_exp(-xm * xm) - target;
        lf dc = 1.0f - xm * tan_t;  // dC/dx, up to the normalisation
        x = x - (dc != 0.0f ? c / dc : LF(0.0f));
    }
    lf sx = lf_erfinv(x), sy = lf_erfinv(2.0f * u2 - 1.0f);
    // rotated to wo's azimuth and unstretched: the microfacet normal (-slope, 1)
    lf mx = (cos_phi * sx - sin_phi * sy) * ax;
    lf my = (sin_phi * sx + cos_phi * sy) * ay;
    return v3_normalize(v3(-mx, -my, LF(1.0f)));
}

// D_wo(h) = G1(wo) max(0, wo.h) D(h) / wo.z with the approximate G1 (Mitsuba's pdf; wo.z > 0).
inline lf beckmann_visible_pdf(lv3 wo, lv3 h, lf ax, lf ay) {
    lf woh = v3_dot(wo, h);
    lf p = beckmann_G1(wo, ax, ay) * woh * beckmann_D(h, ax, ay) / wo.z;
    return ((woh > 0.0f) & (wo.z > 0.0f)) ? p : LF(0.0f);
}

// ---- the rough BSDFs' distribution switch: `beckmann` per lane, GGX in one branch when no lane is Beckmann ----
// A program built with -DMICROFACET_GGX_ONLY (worker/scene_device.py: a scene with no Beckmann
// material) compiles the switch away: its GGX code is the code it had before Beckmann existed.
// Without the define (every other program: tests, bdpt) the switch is live, so no build renders
// a Beckmann record as GGX.
#ifdef MICROFACET_GGX_ONLY
#define MICROFACET_ANY_BECKMANN(m) 0
#else
#define MICROFACET_ANY_BECKMANN(m) lany(m)
#endif

inline lf microfacet_D(lv3 h, lf ax, lf ay, li beckmann) {
    if (!MICROFACET_ANY_BECKMANN(beckmann)) return ggx_D(h, ax, ay);
    return beckmann ? beckmann_D(h, ax, ay) : ggx_D(h, ax, ay);
}

inline lf microfacet_G1(lv3 w, lf ax, lf ay, li beckmann) {
    if (!MICROFACET_ANY_BECKMANN(beckmann)) return ggx_G1(w, ax, ay);
    return beckmann ? beckmann_G1(w, ax, ay) : ggx_G1(w, ax, ay);
}

inline lf microfacet_G2_separable(lv3 wo, lv3 wi, lf ax, lf ay, li beckmann) {
    if (!MICROFACET_ANY_BECKMANN(beckmann)) return ggx_G2_separable(wo, wi, ax, ay);
    return beckmann ? beckmann_G2_separable(wo, wi, ax, ay) : ggx_G2_separable(wo, wi, ax, ay);
}

inline lv3 microfacet_sample_visible(lv3 wo, lv2 u, lf ax, lf ay, li beckmann) {
    if (!MICROFACET_ANY_BECKMANN(beckmann)) return ggx_sample_visible(wo, u, ax, ay);
    return v3_sel(beckmann, beckmann_sample_visible(wo, u, ax, ay), ggx_sample_visible(wo, u, ax, ay));
}

inline lf microfacet_visible_pdf(lv3 wo, lv3 h, lf ax, lf ay, li beckmann) {
    if (!MICROFACET_ANY_BECKMANN(beckmann)) return ggx_visible_pdf(wo, h, ax, ay);
    return beckmann ? beckmann_visible_pdf(wo, h, ax, ay) : ggx_visible_pdf(wo, h, ax, ay);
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
