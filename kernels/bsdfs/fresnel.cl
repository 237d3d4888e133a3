// Fresnel reflectance of smooth interfaces (unpolarised light).
#ifndef BSDFS_FRESNEL_CL
#define BSDFS_FRESNEL_CL

#include "core/lanes.cl"

// Dielectric: cos_i > 0 on the incident side, eta = n_t / n_i.
// Returns F and writes cos_t (> 0) of the refracted direction; F = 1 on total internal reflection.
inline lf fresnel_dielectric(lf cos_i, lf eta, lf* cos_t) {
    lf sin2_t = (1.0f - cos_i * cos_i) / (eta * eta);   // Snell: n_i sin_i = n_t sin_t
    li tir = sin2_t >= 1.0f;
    lf ct = lf_safe_sqrt(1.0f - sin2_t);
    *cos_t = tir ? LF(0.0f) : ct;
    lf rs = (cos_i - eta * ct) / (cos_i + eta * ct);
    lf rp = (eta * cos_i - ct) / (eta * cos_i + ct);
    return tir ? LF(1.0f) : 0.5f * (rs * rs + rp * rp);
}

// Conductor of complex index eta + i k (outside medium index 1), one channel.
inline lf fresnel_conductor1(lf cos_i, lf eta, lf k) {
    lf c2 = cos_i * cos_i;
    lf s2 = 1.0f - c2;
    lf t0 = eta * eta - k * k - s2;
    lf a2b2 = lf_safe_sqrt(t0 * t0 + 4.0f * eta * eta * k * k);
    lf a = lf_safe_sqrt(0.5f * (a2b2 + t0));
    lf t1 = a2b2 + c2;
    lf t2 = 2.0f * a * cos_i;
    lf rs = (t1 - t2) / (t1 + t2);
    lf t3 = c2 * a2b2 + s2 * s2;
    lf t4 = t2 * s2;
    lf rp = rs * (t3 - t4) / (t3 + t4);
    return 0.5f * (rs + rp);
}

inline lv3 fresnel_conductor(lf cos_i, lv3 eta, lv3 k) {
    return v3(fresnel_conductor1(cos_i, eta.x, k.x), fresnel_conductor1(cos_i, eta.y, k.y),
              fresnel_conductor1(cos_i, eta.z, k.z));
}

#endif
