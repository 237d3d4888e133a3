// Lambertian diffuse: f = rho / pi (m.c0 = rho). Sampled by a cosine-weighted
// hemisphere, so weight = rho exactly.
#ifndef BSDFS_DIFFUSE_CL
#define BSDFS_DIFFUSE_CL

inline lv3 diffuse_eval(const Material* m, lv3 wo, lv3 wi) {
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f);
    return v3_sel(ok, v3_scale(m->c0, INV_PI_F * wi.z), v3_splat(LF(0.0f)));
}

inline lf diffuse_pdf(const Material* m, lv3 wo, lv3 wi) {
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f);
    return ok ? wi.z * INV_PI_F : LF(0.0f);
}

inline li diffuse_sample(const Material* m, lv3 wo, lv2 u, BsdfSample* s) {
    s->wi = square_to_cosine_hemisphere(u);
    s->pdf = s->wi.z * INV_PI_F;
    s->weight = m->c0;
    return (wo.z > 0.0f) & (s->pdf > 0.0f);
}

#endif
