// Fresnel reflectance of smooth interfaces (unpolarised light).
#ifndef BSDFS_FRESNEL_CL
#define BSDFS_FRESNEL_CL

#include "core/math.cl"

// Dielectric: cos_i > 0 on the incident side, eta = n_t / n_i.
// Returns F and writes cos_t (> 0) of the refracted direction; F = 1 on total internal reflection.
inline float fresnel_dielectric(float cos_i, float eta, float* cos_t) {
    float sin2_t = (1.0f - cos_i * cos_i) / (eta * eta);   // Snell: n_i sin_i = n_t sin_t
    if (sin2_t >= 1.0f) { *cos_t = 0.0f; return 1.0f; }
    float ct = safe_sqrt(1.0f - sin2_t);
    *cos_t = ct;
    float rs = (cos_i - eta * ct) / (cos_i + eta * ct);
    float rp = (eta * cos_i - ct) / (eta * cos_i + ct);
    return 0.5f * (rs * rs + rp * rp);
}

// Conductor of complex index eta + i k (outside medium index 1), one channel.
inline float fresnel_conductor1(float cos_i, float eta, float k) {
    float c2 = cos_i * cos_i;
    float s2 = 1.0f - c2;
    float t0 = eta * eta - k * k - s2;
    float a2b2 = safe_sqrt(t0 * t0 + 4.0f * eta * eta * k * k);
    float a = safe_sqrt(0.5f * (a2b2 + t0));
    float t1 = a2b2 + c2;
    float t2 = 2.0f * a * cos_i;
    float rs = (t1 - t2) / (t1 + t2);
    float t3 = c2 * a2b2 + s2 * s2;
    float t4 = t2 * s2;
    float rp = rs * (t3 - t4) / (t3 + t4);
    return 0.5f * (rs + rp);
}

inline float3 fresnel_conductor(float cos_i, float3 eta, float3 k) {
    return (float3)(fresnel_conductor1(cos_i, eta.x, k.x),
                    fresnel_conductor1(cos_i, eta.y, k.y),
                    fresnel_conductor1(cos_i, eta.z, k.z));
}

#endif
