// Warping [0,1)^2 onto disks, hemispheres, spheres, cones and triangles.
//
// Each warp comes with its density, so that integrators and the chi-square
// tests use one definition. The derivations are the notes' section 八
// (marginal and conditional densities, inversion).
#ifndef SAMPLING_WARP_CL
#define SAMPLING_WARP_CL

#include "core/math.cl"

// Unit disk, the notes' inversion: r = sqrt(u1), theta = 2 pi u2. pdf 1/pi.
inline float2 square_to_disk(float2 u) {
    float r = sqrt(u.x);
    float2 sc = sincos_2pi(u.y);
    return (float2)(r * sc.y, r * sc.x);
}
inline float square_to_disk_pdf(float2 p) { return (dot(p, p) <= 1.0f) ? INV_PI_F : 0.0f; }

// Uniform hemisphere around +z: z = u1, phi = 2 pi u2. pdf 1/(2 pi).
inline float3 square_to_uniform_hemisphere(float2 u) {
    float z = u.x;
    float r = safe_sqrt(1.0f - z * z);
    float2 sc = sincos_2pi(u.y);
    return (float3)(r * sc.y, r * sc.x, z);
}
inline float square_to_uniform_hemisphere_pdf(float3 v) { return v.z >= 0.0f ? INV_2PI_F : 0.0f; }

// Cosine-weighted hemisphere (Malley: lift the uniform disk). pdf cos(theta)/pi.
inline float3 square_to_cosine_hemisphere(float2 u) {
    float2 d = square_to_disk(u);
    float z = safe_sqrt(1.0f - dot(d, d));
    return (float3)(d.x, d.y, z);
}
inline float square_to_cosine_hemisphere_pdf(float3 v) { return v.z > 0.0f ? v.z * INV_PI_F : 0.0f; }

// Uniform sphere. pdf 1/(4 pi).
inline float3 square_to_uniform_sphere(float2 u) {
    float z = 1.0f - 2.0f * u.x;
    float r = safe_sqrt(1.0f - z * z);
    float2 sc = sincos_2pi(u.y);
    return (float3)(r * sc.y, r * sc.x, z);
}

// Uniform cone of directions around +z with cos(theta) >= cos_max. pdf 1/(2 pi (1 - cos_max)).
inline float3 square_to_uniform_cone(float2 u, float cos_max) {
    float z = 1.0f - u.x * (1.0f - cos_max);
    float r = safe_sqrt(1.0f - z * z);
    float2 sc = sincos_2pi(u.y);
    return (float3)(r * sc.y, r * sc.x, z);
}
inline float square_to_uniform_cone_pdf(float3 v, float cos_max) {
    return v.z >= cos_max ? 1.0f / (TWO_PI_F * (1.0f - cos_max)) : 0.0f;
}

// Blinn-Phong half vectors: cos(theta_h) = u1^(1/(n+1)). pdf (n+1)/(2 pi) cos^n(theta_h).
inline float3 square_to_blinn_phong_half(float2 u, float n) {
    float z = pow(u.x, 1.0f / (n + 1.0f));
    float r = safe_sqrt(1.0f - z * z);
    float2 sc = sincos_2pi(u.y);
    return (float3)(r * sc.y, r * sc.x, z);
}
inline float square_to_blinn_phong_half_pdf(float3 h, float n) {
    return h.z > 0.0f ? (n + 1.0f) * INV_2PI_F * pow(h.z, n) : 0.0f;
}

// Uniform barycentrics (b1, b2) on a triangle: b1 = 1 - sqrt(u1), b2 = u2 sqrt(u1).
inline float2 square_to_uniform_triangle(float2 u) {
    float s = sqrt(u.x);
    return (float2)(1.0f - s, u.y * s);
}

#endif
