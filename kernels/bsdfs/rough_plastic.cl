// Rough plastic: a Lambertian base of albedo rho under a rough dielectric coat
// of index eta (relative to the outside), Mitsuba 3's `roughplastic` (Weidlich &
// Wilkie 2007, "Arbitrarily Layered Micro-Facet Surfaces"):
//
//   f = ks F(wo.h) D(h) G2(wo, wi) / (4 wo.z wi.z)                              specular (GGX or Beckmann, microfacet.cl;
//                                                                                G2 = G1(wo) G1(wi) as Mitsuba's roughplastic)
//     + rho t(wi.z) t(wo.z) / (pi eta^2 (1 - R_int rho))                        diffuse
//
// F = F_dielectric(., eta) (fresnel.cl). The diffuse term: light enters through
// the rough coat's transmittance t(wi.z), scatters in the base, bounces between
// base and coat (the series sum 1 / (1 - R_int rho), R_int = the coat's
// reflectance of diffuse light from inside, fdr_int), and leaves through t(wo.z),
// its radiance scaled by 1/eta^2 (nonlinear = true: the physical series; Mitsuba's
// default nonlinear = false divides by 1 - R_int instead, keeping the albedo linear
// in rho: the host maps rho so, kernels/layout/materials.py). t is the coat's table
// (worker/rough_coat_transmittance.py: the rough interface's single-scattering
// transmittance at cos = k / 63, Mitsuba's quadrature), interpolated linearly as
// Mitsuba's lerp_gather, and R_int its mean of the rough reflectance from inside,
// as Mitsuba's m_external_transmittance and m_internal_reflectance. A coat without
// a table (a roughness_texture: its alpha varies over the surface, where Mitsuba's
// roughplastic takes a scalar) takes the smooth interface's t = 1 - F and R_int =
// F_dr(1/eta) (worker/fresnel_diffuse.py), Mitsuba's `plastic`'s model.
//
// Sampling picks the specular lobe with probability
//   p_s = (1 - t(wo.z)) w_s / ((1 - t(wo.z)) w_s + t(wo.z) (1 - w_s)),  w_s = lum(ks) / (lum(ks) + lum(rho))
// (Mitsuba's specular sampling weight, with luminances where Mitsuba takes channel
// means: the same for grey albedos, a variance difference only), draws visible
// normals for it and the cosine hemisphere otherwise; pdf is the mixture
// p_s pdf_spec + (1 - p_s) cos/pi.
//
// Included by bsdfs/bsdf.cl (after BsdfSample); lane-generic, local frame, wo.z > 0.
#ifndef BSDFS_ROUGH_PLASTIC_CL
#define BSDFS_ROUGH_PLASTIC_CL

#include "bsdfs/fresnel.cl"
#include "bsdfs/microfacet.cl"
#include "sampling/warp.cl"

typedef struct {
    lv3 rho;     // diffuse albedo of the base
    lv3 ks;      // specular reflectance multiplier of the coat (1 for a physical coat)
    lf eta;      // coat index / outside index
    lf fdr_int;  // diffuse Fresnel reflectance of the coat from inside (index 1/eta)
    lf ax, ay;   // alpha of the coat
    li beckmann; // the coat's distribution: Beckmann (a lane mask), else GGX
    __global const float* tables;  // where the coat tables lie (the materials buffer: material_rough_plastic)
    li coat_at;  // the float index in `tables` of this coat's transmittance table, or 0: the smooth coat's 1 - F
} RoughPlastic;

// The coat's transmittance t(cos) for light crossing it at cos theta = c: its table
// (worker/rough_coat_transmittance.py: ROUGH_COAT_RES values at cos = k / (RES - 1)),
// interpolated linearly as Mitsuba's lerp_gather does, where the plastic has one; the
// smooth interface's 1 - F(c) elsewhere (a textured alpha).
#define ROUGH_COAT_RES 64
inline lf rough_plastic_transmittance(const RoughPlastic* p, lf c) {
    c = lf_max(c, LF(0.0f));
    lf cos_t;
    lf t = 1.0f - fresnel_dielectric(c, p->eta, &cos_t);
    const li on = p->coat_at > 0;
    if (lany(on)) {
        const lf x = c * (float)(ROUGH_COAT_RES - 1);
        li i = lf_to_li(x);
        i = i < ROUGH_COAT_RES - 2 ? i : LI(ROUGH_COAT_RES - 2);
        const lf w = x - li_to_lf(i);
        const li at = on ? p->coat_at + i : LI(0);
        const lf v0 = gather_f(p->tables, at), v1 = gather_f(p->tables, on ? at + 1 : LI(0));
        t = on ? v0 + w * (v1 - v0) : t;
    }
    return t;
}

inline lf rough_plastic_spec_prob(const RoughPlastic* p, lv3 wo) {
    lf to = rough_plastic_transmittance(p, wo.z);
    lf s = v3_luminance(p->ks), d = v3_luminance(p->rho);
    lf ws = (s + d) > 0.0f ? s / (s + d) : LF(0.0f);
    lf a = (1.0f - to) * ws, b = to * (1.0f - ws);
    return (a + b) > 0.0f ? a / (a + b) : LF(0.0f);
}

inline lv3 rough_plastic_eval(const RoughPlastic* p, lv3 wo, lv3 wi) {
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f);
    lv3 h = v3_add(wo, wi);
    lf hl = v3_dot(h, h);
    ok = ok & (hl > 0.0f);
    h = v3_scale(h, lf_rsqrt(ok ? hl : LF(1.0f)));
    lf cos_t;
    lf Fh = fresnel_dielectric(v3_dot(wo, h), p->eta, &cos_t);
    lf spec = Fh * microfacet_D(h, p->ax, p->ay, p->beckmann) * microfacet_G2_separable(wo, wi, p->ax, p->ay, p->beckmann) / (4.0f * wo.z);
    lf dk = rough_plastic_transmittance(p, wi.z) * rough_plastic_transmittance(p, wo.z) * wi.z * INV_PI_F / (p->eta * p->eta);
    lv3 diff = v3(p->rho.x / (1.0f - p->fdr_int * p->rho.x), p->rho.y / (1.0f - p->fdr_int * p->rho.y),
                  p->rho.z / (1.0f - p->fdr_int * p->rho.z));
    lv3 f = v3_add(v3_scale(p->ks, spec), v3_scale(diff, dk));
    return v3_sel(ok, f, v3_splat(LF(0.0f)));
}

inline lf rough_plastic_pdf(const RoughPlastic* p, lv3 wo, lv3 wi) {
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f);
    lf ps = rough_plastic_spec_prob(p, wo);
    lv3 h = v3_add(wo, wi);
    lf hl = v3_dot(h, h);
    ok = ok & (hl > 0.0f);
    h = v3_scale(h, lf_rsqrt(ok ? hl : LF(1.0f)));
    lf spec = microfacet_G1(wo, p->ax, p->ay, p->beckmann) * microfacet_D(h, p->ax, p->ay, p->beckmann) / (4.0f * wo.z);
    return ok ? ps * spec + (1.0f - ps) * wi.z * INV_PI_F : LF(0.0f);
}

inline li rough_plastic_sample(const RoughPlastic* p, lv3 wo, lf u_lobe, lv2 u, BsdfSample* s) {
    lf ps = rough_plastic_spec_prob(p, wo);
    li spec = u_lobe < ps;
    lv3 wi = v3_splat(LF(0.0f));
    if (lany(spec)) {
        lv3 h = microfacet_sample_visible(wo, u, p->ax, p->ay, p->beckmann);
        wi = v3_sub(v3_scale(h, 2.0f * v3_dot(wo, h)), wo);
    }
    if (!lall(spec)) wi = v3_sel(spec, wi, square_to_cosine_hemisphere(u));
    s->wi = wi;
    s->pdf = rough_plastic_pdf(p, wo, wi);
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f) & (s->pdf > 0.0f);
    s->pdf = ok ? s->pdf : LF(0.0f);
    s->weight = v3_scale(rough_plastic_eval(p, wo, wi), ok ? 1.0f / s->pdf : LF(0.0f));
    s->delta = LI(0);
    s->eta = LF(1.0f);
    return ok;
}

#endif
