// Smooth plastic: a Lambertian base of albedo rho under a smooth dielectric coat of
// index eta (relative to the outside): Mitsuba 3's `plastic` (src/bsdfs/plastic.cpp),
// term for term.
//
//   f = ks F(wo.z) delta(wi - reflect(wo)) / wi.z                               specular: a delta lobe
//     + rho / (1 - F_dr [rho]) (1 - F(wi.z)) (1 - F(wo.z)) / (pi eta^2)         diffuse
//
// F = F_dielectric(., eta) (fresnel.cl). Light enters through the coat's
// transmittance 1 - F(wi.z), scatters in the base, bounces between base and coat,
// and leaves through 1 - F(wo.z), its radiance scaled by 1/eta^2. The bounces sum
// to 1 / (1 - F_dr rho) with `nonlinear` (the physical series: saturates colours),
// and to Mitsuba's default 1 / (1 - F_dr) without it (linear in rho, so a texture
// keeps its colours). F_dr = the coat's diffuse reflectance seen from inside
// (Mitsuba's m_fdr_int; worker/fresnel_diffuse.py computes it for 1/eta; Mitsuba's
// m_fdr_ext is computed there but never used, nor is it here).
//
// eval and pdf hold the diffuse lobe only (the delta lobe has no density): next-event
// estimation sees the diffuse part, and a sampled specular bounce is flagged delta.
// Sampling picks the specular lobe with probability
//   p_s = F(wo.z) w_s / (F(wo.z) w_s + (1 - F(wo.z)) (1 - w_s)),
//   w_s = mean(ks) / (mean(rho) + mean(ks))      (Mitsuba's specular_sampling_weight:
//                                                 channel means, a texture's mean; host-side)
// and the cosine hemisphere otherwise (pdf (1 - p_s) cos / pi). Its weights are
// Mitsuba's: ks F / p_s for the reflection, the diffuse term / ((1 - p_s) cos / pi).
// One-sided, as Mitsuba's: black for wo.z <= 0 or wi.z <= 0.
//
// Included by bsdfs/bsdf.cl (after BsdfSample); lane-generic, local frame.
#ifndef BSDFS_PLASTIC_CL
#define BSDFS_PLASTIC_CL

#include "bsdfs/fresnel.cl"
#include "sampling/warp.cl"

typedef struct {
    lv3 rho;       // diffuse albedo of the base (diffuse_reflectance)
    lv3 ks;        // specular reflectance multiplier of the coat (1 for a physical coat)
    lf eta;        // coat index / outside index
    lf fdr_int;    // diffuse Fresnel reflectance of the coat from inside (index 1/eta)
    lf ws;         // the specular lobe's sampling weight w_s
    li nonlinear;  // the series 1 / (1 - F_dr rho) (mask), else 1 / (1 - F_dr)
} Plastic;

inline lf plastic_fresnel(const Plastic* p, lf cos_theta) {
    lf cos_t;
    return fresnel_dielectric(lf_max(cos_theta, LF(0.0f)), p->eta, &cos_t);
}

// The probability of sampling the specular lobe at wo, given F(wo.z).
inline lf plastic_spec_prob(const Plastic* p, lf Fo) {
    lf a = Fo * p->ws, b = (1.0f - Fo) * (1.0f - p->ws);
    return (a + b) > 0.0f ? a / (a + b) : LF(0.0f);
}

// rho / (1 - F_dr rho) per channel with `nonlinear`, rho / (1 - F_dr) without.
inline lv3 plastic_base(const Plastic* p) {
    lv3 d = v3(1.0f - p->fdr_int * (p->nonlinear ? p->rho.x : LF(1.0f)), 1.0f - p->fdr_int * (p->nonlinear ? p->rho.y : LF(1.0f)),
               1.0f - p->fdr_int * (p->nonlinear ? p->rho.z : LF(1.0f)));
    return v3(p->rho.x / d.x, p->rho.y / d.y, p->rho.z / d.z);
}

// The diffuse lobe times cos theta_i (without the 1/pi cos factor's pdf), given F(wo.z).
inline lv3 plastic_diffuse(const Plastic* p, lf Fo, lv3 wi) {
    lf Fi = plastic_fresnel(p, wi.z);
    return v3_scale(plastic_base(p), (1.0f - Fi) * (1.0f - Fo) / (p->eta * p->eta));
}

inline lv3 plastic_eval(const Plastic* p, lv3 wo, lv3 wi) {
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f);
    lv3 f = v3_scale(plastic_diffuse(p, plastic_fresnel(p, wo.z), wi), wi.z * INV_PI_F);
    return v3_sel(ok, f, v3_splat(LF(0.0f)));
}

inline lf plastic_pdf(const Plastic* p, lv3 wo, lv3 wi) {
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f);
    lf ps = plastic_spec_prob(p, plastic_fresnel(p, wo.z));
    return ok ? (1.0f - ps) * wi.z * INV_PI_F : LF(0.0f);
}

inline li plastic_sample(const Plastic* p, lv3 wo, lf u_lobe, lv2 u, BsdfSample* s) {
    lf Fo = plastic_fresnel(p, wo.z);
    lf ps = plastic_spec_prob(p, Fo);
    li spec = u_lobe < ps;
    lv3 wi = v3_sel(spec, reflect_local(wo), square_to_cosine_hemisphere(u));
    lf pdf = spec ? ps : (1.0f - ps) * wi.z * INV_PI_F;
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f) & (pdf > 0.0f);
    // the diffuse weight: f cos / ((1 - p_s) cos / pi), the cosines cancelled
    lv3 w_diff = v3_scale(plastic_diffuse(p, Fo, wi), 1.0f / lf_max(1.0f - ps, LF(1e-30f)));
    lv3 w_spec = v3_scale(p->ks, Fo / lf_max(ps, LF(1e-30f)));
    s->wi = wi;
    s->pdf = ok ? pdf : LF(0.0f);
    s->weight = v3_sel(ok, v3_sel(spec, w_spec, w_diff), v3_splat(LF(0.0f)));
    s->delta = ok & spec;
    s->eta = LF(1.0f);
    return ok;
}

#endif
