// Ray–sphere intersection for a packet of GEOM_PACKET_W spheres.
//
// The quadratic |o + t d - c|^2 = r^2 (pbrt-v4 §6.2.2), i.e. a t^2 + 2 b t + c0 = 0 with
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

#include "geometry/ellipsoid_intersector.cl"

// Whether a packet has ellipsoid lanes (radius < 0: geometry/ellipsoid_intersector.cl).
inline bool sph_packet_has_ellipsoids(__global const float* restrict pk) {
    return pk_any(PK_LOAD(pk, SPH_RADIUS_ROW) < (PKF)(0.0f));
}

inline PKF sph_sqrt(PKF x) {
    PkLanes l;
    l.v = GEOM_MAX(x, (PKF)(0.0f));
    for (int i = 0; i < GEOM_PACKET_W; ++i) l.a[i] = __builtin_sqrtf(l.a[i]);
    return l.v;
}

// One text of the test for both ways it runs (as geometry/triangle_intersector_moeller.cl):
// SPHERE_TEST_DEFINE(P, PT, RT, VF, VI, LOAD, SQRT, MIN) defines type P##Quadratic and
// P##_quadratic (ok: the lanes whose line meets the sphere), P##_root (the hit distance,
// > 0 where the ray hits); PT, RT, VF, VI, LOAD as there, SQRT a square root of the
// non-negative part, MIN the lane minimum. The per-ray traversal tests the
// quadratic's lanes before it takes a root.
#define SPHERE_TEST_DEFINE(P, PT, RT, VF, VI, LOAD, SQRT, MIN)                                              \
typedef struct { VF fx, fy, fz, b, disc; VI ok; } P##Quadratic;                                             \
inline P##Quadratic P##_quadratic(__global const float* restrict pk, int k, RT ox, RT oy, RT oz,             \
                                  RT dx, RT dy, RT dz, RT a, RT inva) {                                     \
    P##Quadratic q;                                                                                         \
    q.fx = ox - LOAD(pk, k, SPH_C_X_ROW);                                                                   \
    q.fy = oy - LOAD(pk, k, SPH_C_Y_ROW);                                                                   \
    q.fz = oz - LOAD(pk, k, SPH_C_Z_ROW);                                                                   \
    const PT rad = LOAD(pk, k, SPH_RADIUS_ROW);                                                             \
    const PT rr = rad * rad;                                                                                \
    q.b = q.fx * dx + q.fy * dy + q.fz * dz;                                                                \
    const VF kk = q.b * inva;                                                                               \
    const VF lx = q.fx - kk * dx, ly = q.fy - kk * dy, lz = q.fz - kk * dz;                                 \
    q.disc = a * (rr - (lx * lx + ly * ly + lz * lz));                                                      \
    q.ok = q.disc >= 0.0f;                                                                                  \
    return q;                                                                                               \
}                                                                                                           \
/* outside: the near root; on the surface or inside, moving inward: q / a (far);   */                       \
/* inside moving outward: c0 / q (far); on the surface moving outward: none (-1)   */                       \
inline VF P##_root(__global const float* restrict pk, int k, const P##Quadratic* q, RT inva) {              \
    const PT rad = LOAD(pk, k, SPH_RADIUS_ROW);                                                             \
    const PT rr = rad * rad;                                                                                \
    const VF ff = q->fx * q->fx + q->fy * q->fy + q->fz * q->fz;                                            \
    const VF c0 = ff - rr;                                                                                  \
    const VF tol = SPH_TOL * (ff + LOAD(pk, k, SPH_TOLBASE_ROW));                                           \
    const VF sq = SQRT(q->disc);                                                                            \
    const VI inward = q->b < 0.0f;                                                                          \
    const VF qq = inward ? sq - q->b : -(q->b + sq);                                                        \
    const VF t0 = c0 / (qq == 0.0f ? (VF)(1.0f) : qq);                                                      \
    const VF t1 = qq * inva;                                                                                \
    return c0 > tol ? MIN(t0, t1) : (inward ? t1 : (c0 < -tol ? t0 : (VF)(-1.0f)));                         \
}

// The per-ray instance: the packet's spheres in the lanes (k unused).
#define SPH_PK_LOAD(pk, k, row) PK_LOAD(pk, row)
SPHERE_TEST_DEFINE(sph_pk, PKF, float, PKF, PKI, SPH_PK_LOAD, sph_sqrt, GEOM_MIN)

// Closest sphere of the packet with t < *t: updates *t, *prim (-(index + 1)) and *u, *v
// (0 for a sphere, an ellipsoid's octahedral normal).
inline bool sph_packet_closest(__global const float* restrict pk, float3 o, float3 d, float a, float inva, float time,
                               float* t, int* prim, float* u, float* v) {
    // ellipsoid and moving-sphere lanes first (their NaN centres never pass the sphere test below)
    const bool ell = sph_packet_has_ellipsoids(pk) && ell_packet_hit(pk, o, d, time, t, prim, u, v, 0);
    const sph_pkQuadratic q = sph_pk_quadratic(pk, 0, o.x, o.y, o.z, d.x, d.y, d.z, a, inva);
    if (!pk_any(q.ok)) return ell;
    const PKF th = sph_pk_root(pk, 0, &q, inva);
    const PKI ok = q.ok & (th > 0.0f) & (th < (PKF)(*t));
    if (!pk_any(ok)) return ell;
    PkLanes tm;
    tm.v = ok ? th : (PKF)(RAY_TMAX_F);
    const float best = pk_hmin(tm.v);
    int lane = 0;
    for (int i = GEOM_PACKET_W - 1; i >= 0; --i)
        if (tm.a[i] == best) lane = i;
    *t = best;
    *u = *v = 0.0f;
    *prim = -as_int(pk[SPH_ID_ROW * GEOM_PACKET_W + lane]) - 1;
    return true;
}

inline bool sph_packet_any(__global const float* restrict pk, float3 o, float3 d, float a, float inva, float time, float tmax) {
    if (sph_packet_has_ellipsoids(pk)) {
        float t = tmax, u, v;
        int prim;
        if (ell_packet_hit(pk, o, d, time, &t, &prim, &u, &v, 1)) return true;
    }
    const sph_pkQuadratic q = sph_pk_quadratic(pk, 0, o.x, o.y, o.z, d.x, d.y, d.z, a, inva);
    if (!pk_any(q.ok)) return false;
    const PKF th = sph_pk_root(pk, 0, &q, inva);
    return pk_any(q.ok & (th > 0.0f) & (th < (PKF)(tmax)));
}

#endif
