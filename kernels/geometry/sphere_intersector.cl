// Ray–sphere intersection for a packet of GEOM_PACKET_W spheres.
//
// The notes' quadratic |o + t d - c|^2 = r^2, i.e. a t^2 + 2 b t + c0 = 0 with
// f = o - c, a = d.d, b = f.d, c0 = f.f - r^2, solved the numerically robust
// way (Ray Tracing Gems ch. 7, as pbrt-v4):
//   discriminant  b^2 - a c0 = a (r^2 - |f - (b/a) d|^2)   (no cancellation of b^2 against a c0)
//   q = -b - sign(b) sqrt(disc),  roots c0 / q and q / a    (no cancellation of -b against sqrt)
// Rays that start on the surface (|c0| <= tol: within float rounding of it,
// tol = SPH_TOL (f.f + r (r + |c|_inf))) never hit the surface they start on:
// leaving outward they miss, going inward they hit the far side only. Rays
// from outside take the near root, rays from inside the far root.
#ifndef GEOMETRY_SPHERE_INTERSECTOR_CL
#define GEOMETRY_SPHERE_INTERSECTOR_CL

#include "core/ray.cl"
#include "geometry/bvh_layout.cl"

#define SPH_TOL 1.0e-6f

inline PKF sph_sqrt(PKF x) {
    PkLanes l;
    l.v = GEOM_MAX(x, (PKF)(0.0f));
    for (int i = 0; i < GEOM_PACKET_W; ++i) l.a[i] = __builtin_sqrtf(l.a[i]);
    return l.v;
}

// Leaves `ok` and th (the hit distance of each lane; ok lanes have th > 0).
#define SPH_PACKET_BODY(pk, o, d, a, inva)                                                 \
    const PKF fx = (o).x - PK_LOAD(pk, 0);                                                \
    const PKF fy = (o).y - PK_LOAD(pk, 1);                                                \
    const PKF fz = (o).z - PK_LOAD(pk, 2);                                                \
    const PKF rad = PK_LOAD(pk, 3);                                                       \
    const PKF rr = rad * rad;                                                             \
    const PKF b = fx * (d).x + fy * (d).y + fz * (d).z;                                   \
    const PKF k = b * (inva);                                                             \
    const PKF lx = fx - k * (d).x, ly = fy - k * (d).y, lz = fz - k * (d).z;              \
    const PKF disc = (a) * (rr - (lx * lx + ly * ly + lz * lz));                          \
    PKI ok = disc >= 0.0f;                                                                \
    if (!pk_any(ok)) return false;                                                        \
    const PKF ff = fx * fx + fy * fy + fz * fz;                                           \
    const PKF c0 = ff - rr;                                                               \
    const PKF tol = SPH_TOL * (ff + PK_LOAD(pk, 4));                                      \
    const PKF sq = sph_sqrt(disc);                                                        \
    const PKI inward = b < 0.0f;                                                          \
    const PKF q = inward ? sq - b : -(b + sq);                                            \
    const PKF t0 = c0 / (q == 0.0f ? (PKF)(1.0f) : q);                                    \
    const PKF t1 = q * (inva);                                                            \
    /* outside: the near root; on the surface or inside, moving inward: q / a (far);  */  \
    /* inside moving outward: c0 / q (far); on the surface moving outward: none       */  \
    const PKF th = c0 > tol ? GEOM_MIN(t0, t1) : (inward ? t1 : (c0 < -tol ? t0 : (PKF)(-1.0f))); \
    ok &= th > 0.0f;

// Closest sphere of the packet with t < *t: updates *t and *prim (-(index + 1)).
inline bool sph_packet_closest(__global const float* restrict pk, float3 o, float3 d, float a, float inva,
                               float* t, int* prim) {
    SPH_PACKET_BODY(pk, o, d, a, inva)
    ok &= th < (PKF)(*t);
    if (!pk_any(ok)) return false;
    PkLanes tm;
    tm.v = ok ? th : (PKF)(RAY_TMAX_F);
    const float best = pk_hmin(tm.v);
    int lane = 0;
    for (int i = GEOM_PACKET_W - 1; i >= 0; --i)
        if (tm.a[i] == best) lane = i;
    *t = best;
    *prim = -as_int(pk[SPH_ID_ROW * GEOM_PACKET_W + lane]) - 1;
    return true;
}

inline bool sph_packet_any(__global const float* restrict pk, float3 o, float3 d, float a, float inva, float tmax) {
    SPH_PACKET_BODY(pk, o, d, a, inva)
    return pk_any(ok & (th < (PKF)(tmax)));
}

#endif
