// Blinn-Phong glossy, energy-normalised (Blinn 1977; the (n+8)/(8 pi) normalisation of
// Akenine-Moller et al., Real-Time Rendering, 4th ed., §9.8):
//   f = kd/pi + ks (n+8)/(8 pi) (N.H)^n,   H = (wo + wi)/|wo + wi|
// m.c0 = kd, m.c1 = ks, m.p0 = n. Sampling picks the glossy lobe with
// probability lum(ks)/(lum(kd)+lum(ks)), draws H from (n+1)/(2 pi) cos^n(theta_h)
// and reflects wo about it (pdf_wi = pdf_h / (4 wo.H)); otherwise the cosine
// lobe. The pdf is the mixture of both, so MIS sees one density.
#ifndef BSDFS_BLINN_PHONG_CL
#define BSDFS_BLINN_PHONG_CL

inline lf blinn_phong_spec_prob(const Material* m) {
    lf d = v3_luminance(m->c0), g = v3_luminance(m->c1);
    return (d + g) > 0.0f ? g / (d + g) : LF(0.0f);
}

inline lv3 blinn_phong_eval(const Material* m, lv3 wo, lv3 wi) {
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f);
    lv3 h = v3_normalize(v3_add(wo, wi));
    lf n = m->p0;
    lf spec = (n + 8.0f) * (1.0f / (8.0f * PI_F)) * lf_pow(lf_max(h.z, LF(0.0f)), n);
    lv3 f = v3_scale(v3_add(v3_scale(m->c0, LF(INV_PI_F)), v3_scale(m->c1, spec)), wi.z);
    return v3_sel(ok, f, v3_splat(LF(0.0f)));
}

inline lf blinn_phong_pdf(const Material* m, lv3 wo, lv3 wi) {
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f);
    lf ps = blinn_phong_spec_prob(m);
    lv3 h = v3_normalize(v3_add(wo, wi));
    lf woh = v3_dot(wo, h);
    lf pdf_spec = woh > 0.0f ? square_to_blinn_phong_half_pdf(h, m->p0) / (4.0f * woh) : LF(0.0f);
    return ok ? ps * pdf_spec + (1.0f - ps) * wi.z * INV_PI_F : LF(0.0f);
}

inline li blinn_phong_sample(const Material* m, lv3 wo, lf u_lobe, lv2 u, BsdfSample* s) {
    lf ps = blinn_phong_spec_prob(m);
    li spec = u_lobe < ps;
    lv3 wi = v3_splat(LF(0.0f));
    if (lany(spec)) {
        lv3 h = square_to_blinn_phong_half(u, m->p0);
        wi = v3_sub(v3_scale(h, 2.0f * v3_dot(wo, h)), wo);
    }
    if (!lall(spec)) wi = v3_sel(spec, wi, square_to_cosine_hemisphere(u));
    s->wi = wi;
    s->pdf = blinn_phong_pdf(m, wo, wi);
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f) & (s->pdf > 0.0f);
    s->weight = v3_scale(blinn_phong_eval(m, wo, wi), ok ? 1.0f / s->pdf : LF(0.0f));
    return ok;
}

#endif
