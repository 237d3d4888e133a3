// Warping [0,1)^2 onto disks, hemispheres, spheres, cones and triangles.
//
// Each warp comes with its density, so that integrators and the chi-square
// tests use one definition. The derivations invert the marginal and conditional
// distribution functions (pbrt-v4 §A.5, "Sampling Multidimensional Functions").
// Lane-generic (core/lanes.cl): the chi-square tests (tests/test_sampling_chi2.py)
// run the scalar instance, tests/test_path_packets.py and tests/test_lanes_microfacet.py
// check that the packet instance gives the same numbers.
#ifndef SAMPLING_WARP_CL
#define SAMPLING_WARP_CL

#include "core/lanes.cl"

// Unit disk by inversion (pbrt-v4 §A.5.1): r = sqrt(u1), theta = 2 pi u2. pdf 1/pi.
inline lv2 square_to_disk(lv2 u) {
    lf r = lf_sqrt(u.x);
    lv2 sc = sincos_2pi(u.y);
    return v2(r * sc.y, r * sc.x);
}
inline lf square_to_disk_pdf(lv2 p) { return (p.x * p.x + p.y * p.y <= 1.0f) ? LF(INV_PI_F) : LF(0.0f); }

// Uniform hemisphere around +z: z = u1, phi = 2 pi u2. pdf 1/(2 pi).
inline lv3 square_to_uniform_hemisphere(lv2 u) {
    lf z = u.x;
    lf r = lf_safe_sqrt(1.0f - z * z);
    lv2 sc = sincos_2pi(u.y);
    return v3(r * sc.y, r * sc.x, z);
}
inline lf square_to_uniform_hemisphere_pdf(lv3 v) { return v.z >= 0.0f ? LF(INV_2PI_F) : LF(0.0f); }

// Cosine-weighted hemisphere (Malley: lift the uniform disk). pdf cos(theta)/pi.
inline lv3 square_to_cosine_hemisphere(lv2 u) {
    lv2 d = square_to_disk(u);
    lf z = lf_safe_sqrt(1.0f - (d.x * d.x + d.y * d.y));
    return v3(d.x, d.y, z);
}
inline lf square_to_cosine_hemisphere_pdf(lv3 v) { return v.z > 0.0f ? v.z * INV_PI_F : LF(0.0f); }

// Uniform sphere. pdf 1/(4 pi).
inline lv3 square_to_uniform_sphere(lv2 u) {
    lf z = 1.0f - 2.0f * u.x;
    lf r = lf_safe_sqrt(1.0f - z * z);
    lv2 sc = sincos_2pi(u.y);
    return v3(r * sc.y, r * sc.x, z);
}

// Uniform cone of directions around +z with cos(theta) >= cos_max. pdf 1/(2 pi (1 - cos_max)).
inline lv3 square_to_uniform_cone(lv2 u, lf cos_max) {
    lf z = 1.0f - u.x * (1.0f - cos_max);
    lf r = lf_safe_sqrt(1.0f - z * z);
    lv2 sc = sincos_2pi(u.y);
    return v3(r * sc.y, r * sc.x, z);
}
inline lf square_to_uniform_cone_pdf(lv3 v, lf cos_max) {
    return v.z >= cos_max ? 1.0f / (TWO_PI_F * (1.0f - cos_max)) : LF(0.0f);
}

// Blinn-Phong half vectors: cos(theta_h) = u1^(1/(n+1)). pdf (n+1)/(2 pi) cos^n(theta_h).
inline lv3 square_to_blinn_phong_half(lv2 u, lf n) {
    lf z = lf_pow(u.x, 1.0f / (n + 1.0f));
    lf r = lf_safe_sqrt(1.0f - z * z);
    lv2 sc = sincos_2pi(u.y);
    return v3(r * sc.y, r * sc.x, z);
}
inline lf square_to_blinn_phong_half_pdf(lv3 h, lf n) {
    return h.z > 0.0f ? (n + 1.0f) * INV_2PI_F * lf_pow(lf_max(h.z, LF(0.0f)), n) : LF(0.0f);
}

// Uniform barycentrics (b1, b2) on a triangle: b1 = 1 - sqrt(u1), b2 = u2 sqrt(u1).
inline lv2 square_to_uniform_triangle(lv2 u) {
    lf s = lf_sqrt(u.x);
    return v2(1.0f - s, u.y * s);
}

// Unit disk, Shirley & Chiu's concentric map (pbrt-v4 section A.5.1,
// SampleUniformDiskConcentric): squares of [-1,1]^2 go to rings, so strata stay
// compact (the thin lens's aperture samples). pdf 1/pi (square_to_disk_pdf).
inline lv2 square_to_disk_concentric(lv2 u) {
    lf ox = 2.0f * u.x - 1.0f, oy = 2.0f * u.y - 1.0f;
    li xmaj = lf_abs(ox) > lf_abs(oy);
    lf r = xmaj ? ox : oy;
    lf num = xmaj ? oy : ox;
    lf den = r != 0.0f ? r : LF(1.0f);
    // theta = pi/4 (oy/ox) or pi/2 - pi/4 (ox/oy), as turns (>= 0 for sincos_2pi)
    lf turns = xmaj ? 1.0f + 0.125f * (num / den) : 0.25f - 0.125f * (num / den);
    lv2 sc = sincos_2pi(turns);
    return v2(r * sc.y, r * sc.x);
}

#endif
