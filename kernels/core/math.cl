// Constants and small vector helpers used by every kernel. float32 throughout.
#ifndef CORE_MATH_CL
#define CORE_MATH_CL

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

// An orthonormal basis around a unit normal n (Duff et al. 2017, branchless).
inline void onb_from_normal(float3 n, float3* t, float3* b) {
    float sign = n.z >= 0.0f ? 1.0f : -1.0f;
    float a = -1.0f / (sign + n.z);
    float bb = n.x * n.y * a;
    *t = (float3)(1.0f + sign * n.x * n.x * a, sign * bb, -sign * n.x);
    *b = (float3)(bb, sign + n.y * n.y * a, -n.y);
}

inline float3 to_world(float3 v, float3 t, float3 b, float3 n) { return v.x * t + v.y * b + v.z * n; }
inline float3 to_local(float3 v, float3 t, float3 b, float3 n) { return (float3)(dot(v, t), dot(v, b), dot(v, n)); }

#endif
