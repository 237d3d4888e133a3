// Phong glossy, energy-normalised (Phong 1975; the physically plausible "modified
// Phong" of Lafortune & Willems 1994, "Using the modified Phong reflectance model
// for physically based rendering", KU Leuven CW197, whose (n+2)/(2 pi) factor makes
// the lobe's albedo 1 at normal incidence and less elsewhere):
//   f = kd/pi + ks (n+2)/(2 pi) (R.wi)^n,   R = the mirror direction of wo
// m.c0 = kd, m.c1 = ks, m.c2 = ambient (added by the integrator, not here), m.p0 = n.
// The glossy lobe is symmetric in wo and wi (R.wi = R'.wo), so f is reciprocal.
// Sampling picks the glossy lobe with probability lum(ks)/(lum(kd)+lum(ks)) and
// draws wi about R from (n+1)/(2 pi) cos^n (the Blinn-Phong half-vector warp about
// R instead of N; directions below the surface are lost, not renormalised);
// otherwise the cosine lobe. The pdf is the mixture of both, so MIS sees one density.
#ifndef BSDFS_PHONG_CL
#define BSDFS_PHONG_CL

inline lf phong_spec_prob(const Material* m) {
    lf d = v3_luminance(m->c0), g = v3_luminance(m->c1);
    return (d + g) > 0.0f ? g / (d + g) : LF(0.0f);
}

inline lf phong_cos_alpha(lv3 wo, lv3 wi) { return lf_max(v3_dot(reflect_local(wo), wi), LF(0.0f)); }

inline lv3 phong_eval(const Material* m, lv3 wo, lv3 wi) {
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f);
    lf n = m->p0;
    lf spec = (n + 2.0f) * INV_2PI_F * lf_pow(phong_cos_alpha(wo, wi), n);
    lv3 f = v3_scale(v3_add(v3_scale(m->c0, LF(INV_PI_F)), v3_scale(m->c1, spec)), wi.z);
    return v3_sel(ok, f, v3_splat(LF(0.0f)));
}

inline lf phong_pdf(const Material* m, lv3 wo, lv3 wi) {
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f);
    lf ps = phong_spec_prob(m);
    lf n = m->p0;
    lf pdf_spec = (n + 1.0f) * INV_2PI_F * lf_pow(phong_cos_alpha(wo, wi), n);
    return ok ? ps * pdf_spec + (1.0f - ps) * wi.z * INV_PI_F : LF(0.0f);
}

inline li phong_sample(const Material* m, lv3 wo, lf u_lobe, lv2 u, BsdfSample* s) {
    lf ps = phong_spec_prob(m);
    li spec = u_lobe < ps;
    lv3 wi = v3_splat(LF(0.0f));
    if (lany(spec)) {
        lv3 r = reflect_local(wo), t, b;
        onb_from_normal(r, &t, &b);
        wi = to_world(square_to_blinn_phong_half(u, m->p0), t, b, r);  // the same cos^n warp, about R
    }
    if (!lall(spec)) wi = v3_sel(spec, wi, square_to_cosine_hemisphere(u));
    s->wi = wi;
    s->pdf = phong_pdf(m, wo, wi);
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f) & (s->pdf > 0.0f);
    s->weight = v3_scale(phong_eval(m, wo, wi), ok ? 1.0f / s->pdf : LF(0.0f));
    return ok;
}

#endif
