// Lane-generic code: the sampler, the warps, the camera, the BSDFs and the lights
// are written once, for LANES samples at a time.
//
//   LANES == 1 (the default): plain scalars; lv2/lv3/lv4 are float2/float3/float4,
//     so scalar integrators (photon, volume) and tests call these functions with
//     ordinary OpenCL types.
//   LANES == 8 or 16 (the path tracer defines it before its first #include): one
//     SIMD lane per sample; lf/li/lu are float8/16, int8/16, uint8/16 and
//     lv3 = { lf x, y, z } (three lane vectors). PoCL vectorises across
//     work-items only for loop-free kernels (POCL-NOTES), so this is how the
//     loop-heavy path tracer uses the SIMD units.
//
// Rules that keep one text valid for both:
//   - lane vectors with the v3_* / v2_* helpers below, never operators on lv3;
//   - masks (li) come from comparisons and & | ! only (a comparison is 1 on a
//     scalar and -1 on a vector lane: never compare a mask with 1, never use ~);
//   - selects are `m ? a : b` on lf/li/lu (component-wise on vectors), v3_sel
//     on lv3; constants that meet a vector select are written LF(x) / LI(x);
//   - `if (lany(m))` runs a block when any lane needs it (on scalars: if (m));
//     the block computes all lanes and the caller merges with m.
// Every builtin here is an operator or a clang __builtin_*: PoCL 3.0 leaves
// OpenCL builtins out of line (see core/math.cl).
#ifndef CORE_LANES_CL
#define CORE_LANES_CL

#include "core/math.cl"

#ifndef LANES
#define LANES 1
#endif

#define LANE_CAT_(a, b) a##b
#define LANE_CAT(a, b) LANE_CAT_(a, b)

#if LANES == 1
typedef float lf;
typedef int li;
typedef uint lu;
typedef float2 lv2;
typedef float3 lv3;
typedef float4 lv4;
typedef uint4 lu4;
typedef int4 li4;
#define lany(m) ((m) != 0)
#define lall(m) ((m) != 0)
#define li_to_lf(x) ((float)(x))
#define lu_to_lf(x) ((float)(x))
#define lf_to_li(x) ((int)(x))
#define lf_as_li(x) as_int(x)
#define li_as_lf(x) as_float(x)
#define lf_as_lu(x) as_uint(x)
#define lu_as_lf(x) as_float(x)
#define li_as_lu(x) ((uint)(x))
#define lu_as_li(x) ((int)(x))
inline lv2 v2(lf x, lf y) { return (float2)(x, y); }
inline lv3 v3(lf x, lf y, lf z) { return (float3)(x, y, z); }
inline lv4 v4(lf x, lf y, lf z, lf w) { return (float4)(x, y, z, w); }
inline lu4 u4(lu x, lu y, lu z, lu w) { return (uint4)(x, y, z, w); }
inline lf lf_sqrt(lf x) { return __builtin_sqrtf(x); }
inline lu reverse_bits32(lu x) { return __builtin_bitreverse32(x); }
#else
typedef LANE_CAT(float, LANES) lf;
typedef LANE_CAT(int, LANES) li;
typedef LANE_CAT(uint, LANES) lu;
typedef struct { lf x, y; } lv2;
typedef struct { lf x, y, z; } lv3;
typedef struct { lf x, y, z, w; } lv4;
typedef struct { lu x, y, z, w; } lu4;
typedef struct { li x, y, z, w; } li4;
#define lany(m) (__builtin_reduce_or(m) != 0)
#define lall(m) (__builtin_reduce_and(m) != 0)
#define li_to_lf(x) __builtin_convertvector((x), lf)
#define lu_to_lf(x) __builtin_convertvector((x), lf)
#define lf_to_li(x) __builtin_convertvector((x), li)
#define lf_as_li(x) LANE_CAT(as_int, LANES)(x)
#define li_as_lf(x) LANE_CAT(as_float, LANES)(x)
#define lf_as_lu(x) LANE_CAT(as_uint, LANES)(x)
#define lu_as_lf(x) LANE_CAT(as_float, LANES)(x)
#define li_as_lu(x) LANE_CAT(as_uint, LANES)(x)
#define lu_as_li(x) LANE_CAT(as_int, LANES)(x)
inline lv2 v2(lf x, lf y) { lv2 r; r.x = x; r.y = y; return r; }
inline lv3 v3(lf x, lf y, lf z) { lv3 r; r.x = x; r.y = y; r.z = z; return r; }
inline lv4 v4(lf x, lf y, lf z, lf w) { lv4 r; r.x = x; r.y = y; r.z = z; r.w = w; return r; }
inline lu4 u4(lu x, lu y, lu z, lu w) { lu4 r; r.x = x; r.y = y; r.z = z; r.w = w; return r; }
// One vsqrtps where the target has it (a per-lane loop through memory was slower).
#if LANES == 16 && defined(__AVX512F__)
inline lf lf_sqrt(lf x) { return __builtin_ia32_sqrtps512(x, 4); }
// 1/sqrt(x): the 14-bit estimate and one Newton step (relative error ~1e-7).
inline lf lf_rsqrt(lf x) {
    const lf r = __builtin_ia32_rsqrt14ps512_mask(x, x, (unsigned short)0xFFFF);
    return r * (1.5f - 0.5f * x * r * r);
}
#define LANE_HAVE_RSQRT 1
#elif LANES == 8 && defined(__AVX__)
inline lf lf_sqrt(lf x) { return __builtin_ia32_sqrtps256(x); }
#else
inline lf lf_sqrt(lf x) {
    union { lf v; float a[LANES]; } u;
    u.v = x;
    for (int l = 0; l < LANES; ++l) u.a[l] = __builtin_sqrtf(u.a[l]);
    return u.v;
}
#endif
// Bit reversal by swaps of halves, quarters, ... (vector shifts and masks; a vpshufb
// nibble-table version measured 5 % slower overall).
inline lu reverse_bits32(lu x) {
    x = (x >> 16) | (x << 16);
    x = ((x >> 8) & 0x00FF00FFu) | ((x & 0x00FF00FFu) << 8);
    x = ((x >> 4) & 0x0F0F0F0Fu) | ((x & 0x0F0F0F0Fu) << 4);
    x = ((x >> 2) & 0x33333333u) | ((x & 0x33333333u) << 2);
    x = ((x >> 1) & 0x55555555u) | ((x & 0x55555555u) << 1);
    return x;
}
#endif

#define LF(x) ((lf)(x))
#define LI(x) ((li)(x))
#define LU(x) ((lu)(x))
// A mask (all lanes alike) from a scalar condition.
#define LMASK(c) (LI(c) != 0)

// Lane views for per-lane loops (gathers, scatters, the per-lane BVH fallback).
typedef union { lf v; float a[LANES]; } lf_lanes;
typedef union { li v; int a[LANES]; } li_lanes;

// The lanes of a mask as bits (lane l = bit l), for loops over the set lanes only
// (a branch per lane on a random mask is mispredicted half the time).
#if LANES == 1
inline int lane_bits(li m) { return m != 0; }
#elif LANES == 8
inline int lane_bits(li m) { return __builtin_reduce_or(m & (li)(1, 2, 4, 8, 16, 32, 64, 128)); }
#else
inline int lane_bits(li m) {
    return __builtin_reduce_or(m & (li)(1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024, 2048, 4096, 8192, 16384, 32768));
}
#endif

inline lf lf_abs(lf x) { return li_as_lf(lf_as_li(x) & LI(0x7FFFFFFF)); }
inline lf lf_min(lf a, lf b) { return a < b ? a : b; }
inline lf lf_max(lf a, lf b) { return a > b ? a : b; }
#ifndef LANE_HAVE_RSQRT
inline lf lf_rsqrt(lf x) { return 1.0f / lf_sqrt(x); }
#endif
inline lf lf_safe_sqrt(lf x) { return lf_sqrt(lf_max(x, LF(0.0f))); }
inline lf lf_sqr(lf x) { return x * x; }
// x^y (PoCL's pow: a library call, once per lane vector)
inline lf lf_pow(lf x, lf y) { return pow(x, y); }

inline lv2 v2_sel(li m, lv2 a, lv2 b) { return v2(m ? a.x : b.x, m ? a.y : b.y); }
inline lv3 v3_splat(lf s) { return v3(s, s, s); }
inline lv3 v3_uni(float3 a) { return v3(LF(a.x), LF(a.y), LF(a.z)); }
inline lv3 v3_add(lv3 a, lv3 b) { return v3(a.x + b.x, a.y + b.y, a.z + b.z); }
inline lv3 v3_sub(lv3 a, lv3 b) { return v3(a.x - b.x, a.y - b.y, a.z - b.z); }
inline lv3 v3_mul(lv3 a, lv3 b) { return v3(a.x * b.x, a.y * b.y, a.z * b.z); }
inline lv3 v3_scale(lv3 a, lf s) { return v3(a.x * s, a.y * s, a.z * s); }
inline lv3 v3_madd(lv3 a, lv3 b, lf s) { return v3(a.x + b.x * s, a.y + b.y * s, a.z + b.z * s); }  // a + b s
inline lv3 v3_neg(lv3 a) { return v3(-a.x, -a.y, -a.z); }
inline lf v3_dot(lv3 a, lv3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline lv3 v3_cross(lv3 a, lv3 b) { return v3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x); }
inline lf v3_length(lv3 a) { return lf_sqrt(v3_dot(a, a)); }
inline lv3 v3_normalize(lv3 a) { return v3_scale(a, lf_rsqrt(v3_dot(a, a))); }
inline lv3 v3_sel(li m, lv3 a, lv3 b) { return v3(m ? a.x : b.x, m ? a.y : b.y, m ? a.z : b.z); }
inline lf v3_max3(lv3 a) { return lf_max(a.x, lf_max(a.y, a.z)); }
inline lv3 v3_abs(lv3 a) { return v3(lf_abs(a.x), lf_abs(a.y), lf_abs(a.z)); }
inline li v3_any_positive(lv3 a) { return (a.x > 0.0f) | (a.y > 0.0f) | (a.z > 0.0f); }
inline li v3_all_finite(lv3 a) {
    // finite: exponent bits not all ones
    li e = LI(0x7F800000);
    return ((lf_as_li(a.x) & e) != e) & ((lf_as_li(a.y) & e) != e) & ((lf_as_li(a.z) & e) != e);
}
inline lf v3_luminance(lv3 c) { return 0.2126f * c.x + 0.7152f * c.y + 0.0722f * c.z; }

// Per-lane loads (gathers) of float4 / int4 records. idx must be a valid index
// in every lane (callers select a safe one for inactive lanes).
#if LANES == 1
inline lv4 gather_f4(__global const float4* p, li idx) { return p[idx]; }
inline li4 gather_i4(__global const int4* p, li idx) { return p[idx]; }
inline lv3 gather_f3(__global const float4* p, li idx) { return p[idx].xyz; }
inline lf gather_f(__global const float* p, li idx) { return p[idx]; }
#else
// One lane-vector gather of floats base[idx] (AVX-512 / AVX2 gathers where the
// compiler targets them, a per-lane loop elsewhere).
#if LANES == 16 && defined(__AVX512F__)
#define LANE_GATHER(base, idx) __builtin_ia32_gathersiv16sf(LF(0.0f), (base), (idx), (unsigned short)0xFFFF, 4)
#elif LANES == 8 && defined(__AVX2__)
#define LANE_GATHER(base, idx) __builtin_ia32_gatherd_ps256(LF(0.0f), (base), (idx), li_as_lf(LI(-1)), 4)
#endif
inline lf gather_f(__global const float* p, li idx) {
#ifdef LANE_GATHER
    return LANE_GATHER(p, idx);
#else
    li_lanes I;
    I.v = idx;
    lf_lanes X;
    for (int l = 0; l < LANES; ++l) X.a[l] = p[I.a[l]];
    return X.v;
#endif
}
inline lv4 gather_f4(__global const float4* p, li idx) {
    __global const float* b = (__global const float*)p;
    const li i = idx << 2;
    return v4(gather_f(b, i), gather_f(b + 1, i), gather_f(b + 2, i), gather_f(b + 3, i));
}
inline li4 gather_i4(__global const int4* p, li idx) {
    lv4 f = gather_f4((__global const float4*)p, idx);
    li4 r;
    r.x = lf_as_li(f.x); r.y = lf_as_li(f.y); r.z = lf_as_li(f.z); r.w = lf_as_li(f.w);
    return r;
}
inline lv3 gather_f3(__global const float4* p, li idx) {
    __global const float* b = (__global const float*)p;
    const li i = idx << 2;
    return v3(gather_f(b, i), gather_f(b + 1, i), gather_f(b + 2, i));
}
#endif
// row[idx] per lane from a table row of at most LANE_TABLE_W = 32 floats: one
// two-source register permute on AVX-512 (instead of a gather).
// (LANE_TABLE_W: kernels/layout/lanes.py)
#if LANES == 16 && defined(__AVX512F__)
inline lf lane_table(__global const float* row, li idx) {
    const lf a = *(__global const lf*)row, b = *(__global const lf*)(row + 16);
    return __builtin_ia32_vpermi2varps512(a, idx, b);
}
#elif LANES == 8 && defined(__AVX2__)
// AVX2: where every lane's index is below 8 (scenes of at most 8 lights or materials: a
// predictable branch), one register permute (vpermps) of the row's first 8 floats instead
// of a gather. Rows are LANE_TABLE_W-float aligned in the tables buffer.
inline lf lane_table(__global const float* row, li idx) {
    if (__builtin_ia32_movmskps256(li_as_lf(idx > 7)) == 0) return __builtin_ia32_permvarsf256(*(__global const lf*)row, idx);
    return gather_f(row, idx);
}
#else
inline lf lane_table(__global const float* row, li idx) { return gather_f(row, idx); }
#endif
inline li lane_table_i(__global const float* row, li idx) { return lf_as_li(lane_table(row, idx)); }
inline lv3 lane_table3(__global const float* row, li idx) {
    return v3(lane_table(row, idx), lane_table(row + LANE_TABLE_W, idx), lane_table(row + 2 * LANE_TABLE_W, idx));
}

inline lv3 v4_xyz(lv4 a) { return v3(a.x, a.y, a.z); }

// sin and cos of 2 pi u for u in [0, 1): quarter-turn reduction and short polynomials
// (max error 1e-8 over the whole turn, fitted here), with no general argument
// reduction; PoCL's cos/sin with theirs took ~17 % of a path-tracing bounce.
// Returns (sin, cos).
inline lv2 sincos_2pi(lf u) {
    lf t = 4.0f * u;
    li qi = lf_to_li(t + 0.5f);       // t >= 0: truncation is floor
    lf x = t - li_to_lf(qi);          // [-0.5, 0.5] quarter turns
    lf x2 = x * x;
    lf s = x * (1.57079631f + x2 * (-0.64596316f + x2 * (0.07967792f + x2 * -0.00459749f)));
    lf c = 1.0f + x2 * (-1.23370054f + x2 * (0.253669285f + x2 * (-0.0208606113f + x2 * 0.000904773239f)));
    // the angle is q pi/2 + x pi/2: quadrant k = q mod 4 rotates (sin, cos)
    li k = qi & 3;
    li odd = (k & 1) != 0;
    lf a = odd ? c : s;
    lf b = odd ? s : c;
    li neg_sin = k >= 2;
    li neg_cos = (k == 1) | (k == 2);
    return v2(neg_sin ? -a : a, neg_cos ? -b : b);
}

// An orthonormal basis around a unit normal n (Duff et al. 2017, branchless).
inline void onb_from_normal(lv3 n, lv3* t, lv3* b) {
    lf sign = n.z >= 0.0f ? LF(1.0f) : LF(-1.0f);
    lf a = -1.0f / (sign + n.z);
    lf bb = n.x * n.y * a;
    *t = v3(1.0f + sign * n.x * n.x * a, sign * bb, -sign * n.x);
    *b = v3(bb, sign + n.y * n.y * a, -n.y);
}

inline lv3 to_world(lv3 v, lv3 t, lv3 b, lv3 n) {
    return v3(v.x * t.x + v.y * b.x + v.z * n.x, v.x * t.y + v.y * b.y + v.z * n.y, v.x * t.z + v.y * b.z + v.z * n.z);
}
inline lv3 to_local(lv3 v, lv3 t, lv3 b, lv3 n) { return v3(v3_dot(v, t), v3_dot(v, b), v3_dot(v, n)); }

#endif
