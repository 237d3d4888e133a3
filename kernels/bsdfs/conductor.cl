// Ideal specular reflection: a perfect mirror (m.c0 = reflectance) or a smooth
// conductor whose reflectance is the Fresnel term of eta + i k (m.c0 = eta,
// m.c1 = k, m.c2 = tint).
#ifndef BSDFS_CONDUCTOR_CL
#define BSDFS_CONDUCTOR_CL

inline int mirror_sample(const Material* m, float3 wo, BsdfSample* s) {
    if (wo.z <= 0.0f) return 0;
    s->wi = reflect_local(wo);
    s->weight = m->c0;
    s->pdf = 1.0f;
    s->delta = 1;
    return 1;
}

inline int conductor_sample(const Material* m, float3 wo, BsdfSample* s) {
    if (wo.z <= 0.0f) return 0;
    s->wi = reflect_local(wo);
    s->weight = m->c2 * fresnel_conductor(wo.z, m->c0, m->c1);
    s->pdf = 1.0f;
    s->delta = 1;
    return 1;
}

#endif
