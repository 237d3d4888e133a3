// Rough dielectric: GGX or Beckmann microfacet reflection and refraction (Walter, Marschner,
// Li, Torrance 2007, "Microfacet Models for Refraction through Rough Surfaces";
// pbrt-v4 section 9.7 "Rough Dielectric BSDF").
//
// eta = n_inside / n_outside, the side +z points into being outside (Mitsuba's
// int_ior / ext_ior). wo may lie on either side; with wo.z > 0 (the path tracer
// orients the frame so) eta is the bsdf.cl eta_rel = n_t / n_i along -wo. Let
// eta' = eta when wo.z > 0, 1/eta otherwise (n_t / n_i for light leaving along
// wo... i.e. the index ratio from wo's side into the other).
//
// The generalized half vector (Walter eq. 16): h = normalize(wo + eta' wi),
// turned to h.z > 0; for reflection eta' = 1 (h = normalize(wo + wi)).
// F = F_dielectric(wo.h) (fresnel.cl), G2 = G1(wo) G1(wi), the separable
// Smith form of Mitsuba 3's roughdielectric (microfacet.cl: microfacet_G2_separable;
// `beckmann`, a lane mask, picks the distribution).
//   reflection   (wo.z wi.z > 0):  f = tint_r F D G2 / (4 |wo.z| |wi.z|)
//   transmission (wo.z wi.z < 0):  f = tint_t (1 - F) D G2 |wi.h| |wo.h| / (|wi.z| |wo.z| (wi.h + wo.h / eta')^2) / eta'^2
// (Walter eq. 21; the last 1/eta'^2 is radiance transport: the path tracer's
// rays carry importance from the camera, radiance / n^2 is invariant).
// Microfacets back-facing either direction (wo.h wo.z < 0 or wi.h wi.z < 0)
// contribute nothing.
//
// Sampling: h from the visible normals of wo (flipped to the upper side), then
// reflect with probability F, refract with 1 - F. The Jacobians:
//   reflection    dh/dwi = 1 / (4 |wo.h|)                     (Walter eq. 14)
//   transmission  dh/dwi = |wi.h| / (wi.h + wo.h / eta')^2    (Walter eq. 17)
// so pdf = D_wo(h) F dh/dwi or D_wo(h) (1 - F) dh/dwi, with D_wo(h) =
// G1(wo) |wo.h| D(h) / |wo.z|, and weight = tint G2 / G1(wo) (/ eta'^2 when refracted).
//
// Included by bsdfs/bsdf.cl (after BsdfSample); lane-generic, local frame.
#ifndef BSDFS_ROUGH_DIELECTRIC_CL
#define BSDFS_ROUGH_DIELECTRIC_CL

#include "bsdfs/fresnel.cl"
#include "bsdfs/microfacet.cl"

// The generalized half vector of (wo, wi), facing +z; *etap = eta' (1 for reflection);
// returns the mask of lanes where it exists and neither direction sees the microfacet's back.
inline li rough_dielectric_half(lv3 wo, lv3 wi, lf eta, lv3* h, lf* etap) {
    li refl = wo.z * wi.z > 0.0f;
    lf ep = refl ? LF(1.0f) : (wo.z > 0.0f ? eta : 1.0f / eta);
    lv3 m = v3_madd(wo, wi, ep);
    lf ml = v3_dot(m, m);
    li ok = (wo.z != 0.0f) & (wi.z != 0.0f) & (ml > 0.0f);
    m = v3_scale(m, lf_rsqrt(ok ? ml : LF(1.0f)));
    m = v3_sel(m.z < 0.0f, v3_neg(m), m);
    ok = ok & (v3_dot(m, wi) * wi.z > 0.0f) & (v3_dot(m, wo) * wo.z > 0.0f);
    *h = m;
    *etap = ep;
    return ok;
}

// Fresnel reflectance at the microfacet h for light arriving along wo (either side).
inline lf rough_dielectric_F(lv3 wo, lv3 h, lf eta) {
    lf c = v3_dot(wo, h);
    lf cos_t;
    return fresnel_dielectric(lf_abs(c), c > 0.0f ? eta : 1.0f / eta, &cos_t);
}

inline lv3 rough_dielectric_eval(lv3 wo, lv3 wi, lf ax, lf ay, li beckmann, lf eta, lv3 tint_r, lv3 tint_t) {
    lv3 h;
    lf etap;
    li ok = rough_dielectric_half(wo, wi, eta, &h, &etap);
    li refl = wo.z * wi.z > 0.0f;
    lf F = rough_dielectric_F(wo, h, eta);
    lf DG = microfacet_D(h, ax, ay, beckmann) * microfacet_G2_separable(wo, wi, ax, ay, beckmann);
    lf aco = lf_abs(wo.z);
    lf r = F * DG / (4.0f * aco);
    lf wih = v3_dot(wi, h), woh = v3_dot(wo, h);
    lf den = wih + woh / etap;
    lf t = (1.0f - F) * DG * lf_abs(wih * woh) / (aco * den * den * etap * etap);
    lv3 f = v3_sel(refl, v3_scale(tint_r, r), v3_scale(tint_t, t));
    return v3_sel(ok & (den != 0.0f), f, v3_splat(LF(0.0f)));
}

inline lf rough_dielectric_pdf(lv3 wo, lv3 wi, lf ax, lf ay, li beckmann, lf eta) {
    lv3 h;
    lf etap;
    li ok = rough_dielectric_half(wo, wi, eta, &h, &etap);
    li refl = wo.z * wi.z > 0.0f;
    lf F = rough_dielectric_F(wo, h, eta);
    lf wih = v3_dot(wi, h), woh = v3_dot(wo, h);
    lf dvis = microfacet_G1(wo, ax, ay, beckmann) * lf_abs(woh) * microfacet_D(h, ax, ay, beckmann) / lf_abs(wo.z);
    lf den = wih + woh / etap;
    lf jac = refl ? 1.0f / (4.0f * lf_abs(woh)) : lf_abs(wih) / (den * den);
    lf p = dvis * jac * (refl ? F : 1.0f - F);
    return (ok & (den != 0.0f)) ? p : LF(0.0f);
}

inline li rough_dielectric_sample(lv3 wo, lf u_lobe, lv2 u, lf ax, lf ay, li beckmann, lf eta, lv3 tint_r, lv3 tint_t, BsdfSample* s) {
    li up = wo.z > 0.0f;
    lv3 h = microfacet_sample_visible(v3_sel(up, wo, v3_neg(wo)), u, ax, ay, beckmann);
    lf woh = v3_dot(wo, h);  // the sign of wo.z
    lf ep = woh > 0.0f ? eta : 1.0f / eta;  // n_t / n_i from wo's side
    lf cos_t;
    lf F = fresnel_dielectric(lf_abs(woh), ep, &cos_t);
    li refl = u_lobe < F;
    // refraction about h turned to wo's side (pbrt-v4 Refract): wi = -wo/ep + (|wo.h|/ep - cos_t) n
    lv3 n = v3_sel(woh > 0.0f, h, v3_neg(h));
    lf inv = 1.0f / ep;
    lv3 wt = v3_add(v3_scale(wo, -inv), v3_scale(n, lf_abs(woh) * inv - cos_t));
    lv3 wr = v3_sub(v3_scale(h, 2.0f * woh), wo);
    lv3 wi = v3_sel(refl, wr, wt);
    li ok = (wo.z != 0.0f) & (woh != 0.0f) & (refl ? (wi.z * wo.z > 0.0f) : (wi.z * wo.z < 0.0f));
    lf g1 = microfacet_G1(wo, ax, ay, beckmann);
    lf dvis = g1 * lf_abs(woh) * microfacet_D(h, ax, ay, beckmann) / lf_abs(wo.z);
    lf wih = v3_dot(wi, h);
    lf den = wih + woh * inv;
    lf jac = refl ? 1.0f / (4.0f * lf_abs(woh)) : lf_abs(wih) / (den * den);
    lf pdf = dvis * jac * (refl ? F : 1.0f - F);
    ok = ok & (pdf > 0.0f);
    lf w = microfacet_G2_separable(wo, wi, ax, ay, beckmann) / g1;
    s->wi = wi;
    s->pdf = ok ? pdf : LF(0.0f);
    s->weight = v3_sel(ok, v3_sel(refl, v3_scale(tint_r, w), v3_scale(tint_t, w * inv * inv)), v3_splat(LF(0.0f)));
    s->delta = LI(0);
    s->eta = refl ? LF(1.0f) : ep;
    return ok;
}

#endif
