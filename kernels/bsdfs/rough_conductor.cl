// Rough conductor: a GGX or Beckmann microfacet reflector with a conductor's Fresnel term
// (Cook-Torrance with Walter et al. 2007's normalisation; pbrt-v4 section 9.6
// "Roughness Using Microfacet Theory", ConductorBxDF):
//
//   f(wo, wi) = scale F(wo.h) D(h) G2(wo, wi) / (4 wo.z wi.z),   h = (wo + wi) / |wo + wi|
//
// Sampling draws h from the visible normals of wo (microfacet.cl) and reflects
// wo about it, so pdf(wi) = D_wo(h) / (4 wo.h) = G1(wo) D(h) / (4 wo.z) and the
// weight is scale F G2 / G1(wo) = scale F G1(wi). G2 = G1(wo) G1(wi), the separable
// Smith form of Mitsuba 3's roughconductor (microfacet.cl: microfacet_G2_separable;
// `beckmann`, a lane mask, picks the distribution).
//
// The Fresnel term has two modes (a lane mask, so lanes may differ):
//   CONDUCTOR_FRESNEL_IOR:  c0 = eta, c1 = k per RGB channel: the exact conductor
//     Fresnel of fresnel.cl (presets: service/scene/conductor_presets.py);
//   CONDUCTOR_FRESNEL_F82:  c0 = F0 (the reflectance colour at normal incidence),
//     c1 = the F82 tint: Hoffman 2023 "Generalization of Adobe's Fresnel Model"
//     (the model of the Adobe Standard Material and OpenPBR's metal),
//       F(mu) = Schlick(F0, mu) - a mu (1 - mu)^6,
//       a = Schlick(F0, mu_b) (1 - tint) / (mu_b (1 - mu_b)^6),  mu_b = 1/7,
//     so that F(mu_b) = tint * Schlick(F0, mu_b) (the F82 dip); tint = 1 is plain
//     Schlick.
// scale (Mitsuba's specular_reflectance) multiplies either.
//
// Included by bsdfs/bsdf.cl (after BsdfSample); lane-generic, local frame, wo.z > 0.
#ifndef BSDFS_ROUGH_CONDUCTOR_CL
#define BSDFS_ROUGH_CONDUCTOR_CL

#include "bsdfs/fresnel.cl"
#include "bsdfs/microfacet.cl"

#define CONDUCTOR_FRESNEL_IOR 0
#define CONDUCTOR_FRESNEL_F82 1

typedef struct {
    li mode;    // CONDUCTOR_FRESNEL_IOR or CONDUCTOR_FRESNEL_F82
    lv3 c0;     // eta | F0
    lv3 c1;     // k   | F82 tint
    lv3 scale;  // specular reflectance multiplier
} ConductorFresnel;

// mu_b = 1/7: mu_b (1 - mu_b)^6 = 6^6 / 7^7
#define F82_MU_B (1.0f / 7.0f)
#define F82_DENOM (46656.0f / 823543.0f)

inline lf fresnel_f82_tint1(lf mu, lf f0, lf tint) {
    lf m = lf_min(lf_max(1.0f - mu, LF(0.0f)), LF(1.0f));
    lf m5 = m * m * m * m * m;
    lf schlick = f0 + (1.0f - f0) * m5;
    const float mb5 = 0.46266437f;  // (1 - 1/7)^5 = (6/7)^5
    lf schlick_b = f0 + (1.0f - f0) * mb5;
    lf a = schlick_b * (1.0f - tint) * (1.0f / F82_DENOM);
    return schlick - a * mu * m5 * m;
}

inline lv3 conductor_fresnel_eval(const ConductorFresnel* fr, lf cos_t) {
    lv3 F = v3_splat(LF(0.0f));
    li ior = fr->mode == CONDUCTOR_FRESNEL_IOR;
    if (lany(ior)) F = fresnel_conductor(cos_t, fr->c0, fr->c1);
    if (!lall(ior)) {
        lv3 g = v3(fresnel_f82_tint1(cos_t, fr->c0.x, fr->c1.x), fresnel_f82_tint1(cos_t, fr->c0.y, fr->c1.y),
                   fresnel_f82_tint1(cos_t, fr->c0.z, fr->c1.z));
        F = v3_sel(ior, F, g);
    }
    return v3_mul(fr->scale, F);
}

inline lv3 rough_conductor_eval(lv3 wo, lv3 wi, lf ax, lf ay, li beckmann, const ConductorFresnel* fr) {
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f);
    lv3 h = v3_add(wo, wi);
    lf hl = v3_dot(h, h);
    ok = ok & (hl > 0.0f);
    h = v3_scale(h, lf_rsqrt(ok ? hl : LF(1.0f)));
    lf c = microfacet_D(h, ax, ay, beckmann) * microfacet_G2_separable(wo, wi, ax, ay, beckmann) / (4.0f * wo.z);
    lv3 f = v3_scale(conductor_fresnel_eval(fr, v3_dot(wo, h)), c);
    return v3_sel(ok, f, v3_splat(LF(0.0f)));
}

inline lf rough_conductor_pdf(lv3 wo, lv3 wi, lf ax, lf ay, li beckmann) {
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f);
    lv3 h = v3_add(wo, wi);
    lf hl = v3_dot(h, h);
    ok = ok & (hl > 0.0f);
    h = v3_scale(h, lf_rsqrt(ok ? hl : LF(1.0f)));
    lf p = microfacet_G1(wo, ax, ay, beckmann) * microfacet_D(h, ax, ay, beckmann) / (4.0f * wo.z);
    return ok ? p : LF(0.0f);
}

inline li rough_conductor_sample(lv3 wo, lv2 u, lf ax, lf ay, li beckmann, const ConductorFresnel* fr, BsdfSample* s) {
    li ok = wo.z > 0.0f;
    lv3 h = microfacet_sample_visible(wo, u, ax, ay, beckmann);
    lf woh = v3_dot(wo, h);
    lv3 wi = v3_sub(v3_scale(h, 2.0f * woh), wo);
    ok = ok & (wi.z > 0.0f) & (woh > 0.0f);
    lf g1 = microfacet_G1(wo, ax, ay, beckmann);
    s->wi = wi;
    s->pdf = ok ? g1 * microfacet_D(h, ax, ay, beckmann) / (4.0f * wo.z) : LF(0.0f);
    ok = ok & (s->pdf > 0.0f);
    lf w = microfacet_G2_separable(wo, wi, ax, ay, beckmann) / g1;
    s->weight = v3_sel(ok, v3_scale(conductor_fresnel_eval(fr, woh), w), v3_splat(LF(0.0f)));
    s->delta = LI(0);
    s->eta = LF(1.0f);
    return ok;
}

#endif
