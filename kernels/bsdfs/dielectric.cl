// Smooth dielectric (glass): Snell refraction with Fresnel reflectance.
// Reflection is chosen with probability F, refraction with 1 - F, so the
// throughput is the tint for both (F / F, (1-F)/(1-F)); refracted radiance is
// scaled by 1/eta^2 (radiance is not conserved across an index change, its
// ratio to n^2 is). m.c0 = tint, m.p0 = ior; eta_rel = n_t / n_i along -wo.
#ifndef BSDFS_DIELECTRIC_CL
#define BSDFS_DIELECTRIC_CL

inline li dielectric_sample(const Material* m, lv3 wo, lf u_lobe, lf eta, BsdfSample* s) {
    lf cos_t;
    lf F = fresnel_dielectric(wo.z, eta, &cos_t);
    s->delta = LMASK(1);
    li refl = u_lobe < F;
    lf inv = 1.0f / eta;
    s->wi = v3_sel(refl, reflect_local(wo), v3(-wo.x * inv, -wo.y * inv, -cos_t));
    s->weight = v3_sel(refl, m->c0, v3_scale(m->c0, inv * inv));
    s->pdf = refl ? F : 1.0f - F;
    s->eta = refl ? LF(1.0f) : eta;
    return wo.z > 0.0f;
}

#endif
