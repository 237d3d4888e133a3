// Ray–triangle intersection, Möller–Trumbore: Cramer's rule on
//   (-d  e1  e2) (t, b1, b2)^T = s,   s = o - v0,
//   (t, b1, b2) = 1 / (s1 . e1) * (s2 . e2,  s1 . s,  s2 . d),   s1 = d x e2,  s2 = s x e1,
// evaluated for a packet of GEOM_PACKET_W triangles at once (one SIMD lane each).
//
// Watertightness: the three edge tests compare the unnormalised barycentrics
// (b1 det, b2 det, (1 - b1 - b2) det) against -tol, where tol bounds their
// float32 rounding error: tol = TRI_TOL |d|_1 scale (|s|_1 + scale), scale =
// |e1|_1 + |e2|_1. In exact arithmetic the two triangles on a shared edge have
// opposite edge functions, so, as long as the rounding stays below tol, at
// least one of them accepts a ray through the edge or a vertex: no ray leaks.
// TRI_TOL is 3.5x the largest rounding error measured on the device
// (tests/test_intersect_triangle.py measures it and checks the margin) and 5x
// the smallest value that let no ray leak in 1.6M rays aimed at the edges and
// vertices of closed meshes (a worst-case rounding bound, never approached in
// practice, is ~3x tol). Triangles grow by ~TRI_TOL x distance / cos(incidence):
// invisible, but at grazing incidence a ray near an edge may report the
// neighbour (the same surface point up to that).
// Degenerate (zero-area) triangles and rays in a triangle's plane fail
// det > TRI_DET_EPS |d|_1 scale^2 and never hit (no division by ~0, no NaN).
#ifndef GEOMETRY_TRIANGLE_MOELLER_CL
#define GEOMETRY_TRIANGLE_MOELLER_CL

#include "core/ray.cl"
#include "geometry/bvh_layout.cl"

#ifndef TRI_TOL  // overridable only for tests
#define TRI_TOL 1.5e-7f
#endif
#define TRI_DET_EPS 1.5e-7f

// Möller–Trumbore on rows p0, e1, e2 of a packet (triangles and parallelograms):
// unnormalised barycentrics uu, vv and distance tt, made positive with det; esc,
// the edges' size, scales the tolerances.
#define MT_PACKET_FRONT(pk, o, d)                                                        \
    const PKF e1x = PK_LOAD(pk, 3), e1y = PK_LOAD(pk, 4), e1z = PK_LOAD(pk, 5);         \
    const PKF e2x = PK_LOAD(pk, 6), e2y = PK_LOAD(pk, 7), e2z = PK_LOAD(pk, 8);         \
    const PKF px = (d).y * e2z - (d).z * e2y;                                             \
    const PKF py = (d).z * e2x - (d).x * e2z;                                             \
    const PKF pz = (d).x * e2y - (d).y * e2x;                                             \
    PKF det = e1x * px + e1y * py + e1z * pz;                                             \
    const PKF sx = (o).x - PK_LOAD(pk, 0);                                                \
    const PKF sy = (o).y - PK_LOAD(pk, 1);                                                \
    const PKF sz = (o).z - PK_LOAD(pk, 2);                                                \
    PKF uu = sx * px + sy * py + sz * pz;                                                 \
    const PKF qx = sy * e1z - sz * e1y;                                                   \
    const PKF qy = sz * e1x - sx * e1z;                                                   \
    const PKF qz = sx * e1y - sy * e1x;                                                   \
    PKF vv = (d).x * qx + (d).y * qy + (d).z * qz;                                        \
    PKF tt = e2x * qx + e2y * qy + e2z * qz;                                              \
    const PKI sgn = PK_AS_I(det) & (PKI)(BVH_EMPTY_REF);                                  \
    det = PK_AS_F(PK_AS_I(det) ^ sgn);                                                    \
    uu = PK_AS_F(PK_AS_I(uu) ^ sgn);                                                      \
    vv = PK_AS_F(PK_AS_I(vv) ^ sgn);                                                      \
    tt = PK_AS_F(PK_AS_I(tt) ^ sgn);                                                      \
    const PKF esc = pk_abs(e1x) + pk_abs(e1y) + pk_abs(e1z) + pk_abs(e2x) + pk_abs(e2y) + pk_abs(e2z);

// Shared front half: unnormalised barycentrics, det made positive, the edge
// tests and t > 0. Leaves `ok` (lanes that hit at some t > 0), tt, uu, vv, det.
#define TRI_PACKET_BODY(pk, o, d, dsc)                                                   \
    MT_PACKET_FRONT(pk, o, d)                                                             \
    const PKF tol = ((dsc) * TRI_TOL) * esc * (pk_abs(sx) + pk_abs(sy) + pk_abs(sz) + esc); \
    PKI ok = (uu >= -tol) & (vv >= -tol) & (uu + vv <= det + tol) &                       \
             (det > ((dsc) * TRI_DET_EPS) * esc * esc) & (tt > 0.0f);

// After a packet body: returns false from the caller unless a lane hits with t < t_max;
// else `best` is the nearest t, `lane` its lowest lane, ul / vl the lanes' unnormalised
// barycentrics and `inv` 1 / det of that lane.
#define MT_PACKET_NEAREST(t_max)                                                          \
    if (!pk_any(ok)) return false;                                                        \
    const PKF th = tt / (ok ? det : (PKF)(1.0f));                                         \
    ok &= th < (PKF)(t_max);                                                              \
    if (!pk_any(ok)) return false;                                                        \
    PkLanes tm, ul, vl, dl;                                                               \
    tm.v = ok ? th : (PKF)(RAY_TMAX_F);                                                   \
    const float best = pk_hmin(tm.v);                                                     \
    int lane = 0;                                                                         \
    for (int i = GEOM_PACKET_W - 1; i >= 0; --i)                                          \
        if (tm.a[i] == best) lane = i;                                                    \
    ul.v = uu;                                                                            \
    vl.v = vv;                                                                            \
    dl.v = det;                                                                           \
    const float inv = 1.0f / dl.a[lane];

// After a packet body: whether any lane hits with 0 < t < t_max (returned from the caller).
#define MT_PACKET_ANY(t_max)                                                              \
    if (!pk_any(ok)) return false;                                                        \
    const PKF th = tt / (ok ? det : (PKF)(1.0f));                                         \
    return pk_any(ok & (th < (PKF)(t_max)));

// Closest hit among the packet's triangles with t < *t: updates *t, *u, *v, *prim.
inline bool tri_packet_closest(__global const float* restrict pk, float3 o, float3 d, float dsc,
                               float* t, float* u, float* v, int* prim) {
    TRI_PACKET_BODY(pk, o, d, dsc)
    MT_PACKET_NEAREST(*t)
    *t = best;
    *u = ul.a[lane] * inv;
    *v = vl.a[lane] * inv;
    *prim = as_int(pk[TRI_ID_ROW * GEOM_PACKET_W + lane]);
    return true;
}

// Any triangle of the packet hit with 0 < t < tmax.
inline bool tri_packet_any(__global const float* restrict pk, float3 o, float3 d, float dsc, float tmax) {
    TRI_PACKET_BODY(pk, o, d, dsc)
    MT_PACKET_ANY(tmax)
}

#endif
