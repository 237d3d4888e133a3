// Blinn-Phong glossy (the notes' model, energy-normalised):
//   f = kd/pi + ks (n+8)/(8 pi) (N.H)^n,   H = (wo + wi)/|wo + wi|
// m.c0 = kd, m.c1 = ks, m.p0 = n. Sampling picks the glossy lobe with
// probability lum(ks)/(lum(kd)+lum(ks)), draws H from (n+1)/(2 pi) cos^n(theta_h)
// and reflects wo about it (pdf_wi = pdf_h / (4 wo.H)); otherwise the cosine
// lobe. The pdf is the mixture of both, so MIS sees one density.
#ifndef BSDFS_BLINN_PHONG_CL
#define BSDFS_BLINN_PHONG_CL

inline float blinn_phong_spec_prob(const Material* m) {
    float d = luminance(m->c0), g = luminance(m->c1);
    return (d + g) > 0.0f ? g / (d + g) : 0.0f;
}

inline float3 blinn_phong_eval(const Material* m, float3 wo, float3 wi) {
    if (wo.z <= 0.0f || wi.z <= 0.0f) return (float3)(0.0f);
    float3 h = normalize(wo + wi);
    float n = m->p0;
    float spec = (n + 8.0f) * (1.0f / (8.0f * PI_F)) * pow(fmax(h.z, 0.0f), n);
    return (m->c0 * INV_PI_F + m->c1 * spec) * wi.z;
}

inline float blinn_phong_pdf(const Material* m, float3 wo, float3 wi) {
    if (wo.z <= 0.0f || wi.z <= 0.0f) return 0.0f;
    float ps = blinn_phong_spec_prob(m);
    float3 h = normalize(wo + wi);
    float woh = dot(wo, h);
    float pdf_spec = woh > 0.0f ? square_to_blinn_phong_half_pdf(h, m->p0) / (4.0f * woh) : 0.0f;
    return ps * pdf_spec + (1.0f - ps) * wi.z * INV_PI_F;
}

inline int blinn_phong_sample(const Material* m, float3 wo, float u_lobe, float2 u, BsdfSample* s) {
    if (wo.z <= 0.0f) return 0;
    float ps = blinn_phong_spec_prob(m);
    if (u_lobe < ps) {
        float3 h = square_to_blinn_phong_half(u, m->p0);
        s->wi = 2.0f * dot(wo, h) * h - wo;
    } else {
        s->wi = square_to_cosine_hemisphere(u);
    }
    if (s->wi.z <= 0.0f) return 0;
    s->pdf = blinn_phong_pdf(m, wo, s->wi);
    if (s->pdf <= 0.0f) return 0;
    s->weight = blinn_phong_eval(m, wo, s->wi) / s->pdf;
    return 1;
}

#endif
