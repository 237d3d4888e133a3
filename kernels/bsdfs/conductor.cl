// Ideal specular reflection: a perfect mirror (m.c0 = reflectance) or a smooth
// conductor whose reflectance is the Fresnel term of eta + i k (m.c0 = eta,
// m.c1 = k, m.c2 = tint).
#ifndef BSDFS_CONDUCTOR_CL
#define BSDFS_CONDUCTOR_CL

inline li mirror_sample(const Material* m, lv3 wo, BsdfSample* s) {
    s->wi = reflect_local(wo);
    s->weight = m->c0;
    s->pdf = LF(1.0f);
    s->delta = LMASK(1);
    return wo.z > 0.0f;
}

inline li conductor_sample(const Material* m, lv3 wo, BsdfSample* s) {
    s->wi = reflect_local(wo);
    s->weight = v3_mul(m->c2, fresnel_conductor(wo.z, m->c0, m->c1));
    s->pdf = LF(1.0f);
    s->delta = LMASK(1);
    return wo.z > 0.0f;
}

#endif
