// Lambertian diffuse: f = rho / pi (m.c0 = rho). Sampled by a cosine-weighted
// hemisphere, so weight = rho exactly.
#ifndef BSDFS_DIFFUSE_CL
#define BSDFS_DIFFUSE_CL

inline float3 diffuse_eval(const Material* m, float3 wo, float3 wi) {
    if (wo.z <= 0.0f || wi.z <= 0.0f) return (float3)(0.0f);
    return m->c0 * (INV_PI_F * wi.z);
}

inline float diffuse_pdf(const Material* m, float3 wo, float3 wi) {
    if (wo.z <= 0.0f || wi.z <= 0.0f) return 0.0f;
    return wi.z * INV_PI_F;
}

inline int diffuse_sample(const Material* m, float3 wo, float2 u, BsdfSample* s) {
    if (wo.z <= 0.0f) return 0;
    s->wi = square_to_cosine_hemisphere(u);
    s->pdf = s->wi.z * INV_PI_F;
    if (s->pdf <= 0.0f) return 0;
    s->weight = m->c0;
    return 1;
}

#endif
