// Constants and small vector helpers used by every kernel. float32 throughout.
#ifndef CORE_MATH_CL
#define CORE_MATH_CL

// PoCL 3.0 (the PyPI build) leaves its builtin library out of line in a large
// kernel: every dot() or normalize() was a call (perf: ~15 % of a bounce). These
// are our own inline versions, overloaded like the builtins, and the builtin names
// (macros in PoCL's _builtin_renames.h) point at them. (Forcing *all* inline
// functions inline as well gained 3-7 % but made LLVM overflow an 8 MB stack while
// compiling the work-group function: not worth the fragility.)
#define OVL inline __attribute__((overloadable))
OVL float cl_dot(float2 a, float2 b) { return a.x * b.x + a.y * b.y; }
OVL float cl_dot(float3 a, float3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
OVL float cl_dot(float4 a, float4 b) { return a.x * b.x + a.y * b.y + a.z * b.z + a.w * b.w; }
OVL float cl_sqrt(float x) { return __builtin_sqrtf(x); }
OVL float cl_rsqrt(float x) { return 1.0f / __builtin_sqrtf(x); }
OVL float cl_fabs(float x) { return __builtin_fabsf(x); }
OVL float2 cl_fabs(float2 v) { return (float2)(__builtin_fabsf(v.x), __builtin_fabsf(v.y)); }
OVL float3 cl_fabs(float3 v) { return (float3)(__builtin_fabsf(v.x), __builtin_fabsf(v.y), __builtin_fabsf(v.z)); }
OVL float4 cl_fabs(float4 v) { return (float4)(cl_fabs(v.xy), cl_fabs(v.zw)); }
OVL float8 cl_fabs(float8 v) { return (float8)(cl_fabs(v.lo), cl_fabs(v.hi)); }
OVL float cl_length(float3 v) { return __builtin_sqrtf(cl_dot(v, v)); }
OVL float3 cl_normalize(float3 v) { return v * (1.0f / __builtin_sqrtf(cl_dot(v, v))); }
OVL float3 cl_cross(float3 a, float3 b) {
    return (float3)(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
OVL float cl_fmin(float a, float b) { return a < b ? a : b; }
OVL float cl_fmax(float a, float b) { return a > b ? a : b; }
OVL float3 cl_fmin(float3 a, float3 b) { return (float3)(cl_fmin(a.x, b.x), cl_fmin(a.y, b.y), cl_fmin(a.z, b.z)); }
OVL float3 cl_fmax(float3 a, float3 b) { return (float3)(cl_fmax(a.x, b.x), cl_fmax(a.y, b.y), cl_fmax(a.z, b.z)); }
OVL float4 cl_fmin(float4 a, float4 b) { return (float4)(cl_fmin(a.xyz, b.xyz), cl_fmin(a.w, b.w)); }
OVL float4 cl_fmax(float4 a, float4 b) { return (float4)(cl_fmax(a.xyz, b.xyz), cl_fmax(a.w, b.w)); }
OVL float3 cl_fmin(float3 a, float b) { return cl_fmin(a, (float3)(b)); }
OVL float3 cl_fmax(float3 a, float b) { return cl_fmax(a, (float3)(b)); }
OVL float3 cl_sqrt(float3 v) { return (float3)(__builtin_sqrtf(v.x), __builtin_sqrtf(v.y), __builtin_sqrtf(v.z)); }
OVL float4 cl_sqrt(float4 v) { return (float4)(cl_sqrt(v.xyz), __builtin_sqrtf(v.w)); }
#undef dot
#define dot cl_dot
#undef sqrt
#define sqrt cl_sqrt
#undef rsqrt
#define rsqrt cl_rsqrt
#undef fabs
#define fabs cl_fabs
#undef length
#define length cl_length
#undef normalize
#define normalize cl_normalize
#undef cross
#define cross cl_cross
#undef fmin
#define fmin cl_fmin
#undef fmax
#define fmax cl_fmax

#define PI_F        3.14159265358979323846f
#define INV_PI_F    0.31830988618379067154f
#define INV_2PI_F   0.15915494309189533577f
#define INV_4PI_F   0.07957747154594766788f
#define TWO_PI_F    6.28318530717958647692f
// A large finite "miss" distance: with fast-math an INFINITY sentinel lets the
// compiler assume no infinities and breaks traversal (see POCL-NOTES).
#define RAY_TMAX_F  3.0e38f
#define ONE_MINUS_EPS_F 0.99999994f

inline float luminance(float3 c) { return 0.2126f * c.x + 0.7152f * c.y + 0.0722f * c.z; }
inline float max3(float3 v) { return fmax(v.x, fmax(v.y, v.z)); }
inline float sqr(float x) { return x * x; }
inline float safe_sqrt(float x) { return sqrt(fmax(x, 0.0f)); }

// A unit vector in 32 bits: octahedral mapping, 16 bits per coordinate (~1e-4 rad).
inline uint encode_unit_vector(float3 n) {
    float s = fabs(n.x) + fabs(n.y) + fabs(n.z);
    float2 p = (float2)(n.x, n.y) / s;
    if (n.z < 0.0f) {
        float2 q = (float2)(1.0f - fabs(p.y), 1.0f - fabs(p.x));
        p = (float2)(p.x >= 0.0f ? q.x : -q.x, p.y >= 0.0f ? q.y : -q.y);
    }
    uint ux = (uint)(fmin(fmax(p.x * 0.5f + 0.5f, 0.0f), 1.0f) * 65535.0f + 0.5f);
    uint uy = (uint)(fmin(fmax(p.y * 0.5f + 0.5f, 0.0f), 1.0f) * 65535.0f + 0.5f);
    return ux | (uy << 16);
}

inline float3 decode_unit_vector(uint e) {
    float2 p = (float2)((float)(e & 0xFFFFu), (float)(e >> 16)) * (2.0f / 65535.0f) - 1.0f;
    float3 n = (float3)(p.x, p.y, 1.0f - fabs(p.x) - fabs(p.y));
    float t = fmax(-n.z, 0.0f);
    n.x += n.x >= 0.0f ? -t : t;
    n.y += n.y >= 0.0f ? -t : t;
    return normalize(n);
}

#endif
