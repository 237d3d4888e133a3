// Smooth dielectric (glass): Snell refraction with Fresnel reflectance.
// Reflection is chosen with probability F, refraction with 1 - F, so the
// throughput is the tint for both (F / F, (1-F)/(1-F)); refracted radiance is
// scaled by 1/eta^2 (radiance is not conserved across an index change, its
// ratio to n^2 is). m.c0 = tint, m.p0 = ior; eta_rel = n_t / n_i along -wo.
#ifndef BSDFS_DIELECTRIC_CL
#define BSDFS_DIELECTRIC_CL

inline int dielectric_sample(const Material* m, float3 wo, float u_lobe, float eta, BsdfSample* s) {
    if (wo.z <= 0.0f) return 0;
    float cos_t;
    float F = fresnel_dielectric(wo.z, eta, &cos_t);
    s->delta = 1;
    if (u_lobe < F) {
        s->wi = reflect_local(wo);
        s->weight = m->c0;
        s->pdf = F;
        s->eta = 1.0f;
    } else {
        float inv = 1.0f / eta;
        s->wi = (float3)(-wo.x * inv, -wo.y * inv, -cos_t);
        s->weight = m->c0 * (inv * inv);
        s->pdf = 1.0f - F;
        s->eta = eta;
    }
    return 1;
}

#endif
