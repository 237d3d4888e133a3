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

// One text of the arithmetic and the edge tests, for both ways the renderer runs them
// (as Embree keeps its 1-ray and K-ray intersectors side by side):
//   a packet of GEOM_PACKET_W triangles against one ray (the per-ray traversal,
//     geometry/bvh_traverse.cl: instantiated below as mt_pk, lanes = triangles), and
//   one triangle against a packet of LANES rays (the path tracer's packet traversal,
//     integrators/packet_trace.cl instantiates mt_rays, lanes = rays).
// MOELLER_TRUMBORE_DEFINE(P, PT, RT, VF, VI, LOAD, AS_I, AS_F, ABS) defines type P##Hit
// and the functions P##_front, P##_tri and P##_par: PT is the type of a primitive's
// values (LOAD(pk, k, row) reads row `row` of packet pk, lane or triangle k), RT the
// type of a ray's, VF / VI the lane types of the results (AS_I / AS_F their bit casts,
// ABS |x|). The rows are the triangle packet's (TRI_*_ROW); a parallelogram packet
// starts with the same nine (kernels/layout/bvh.py).
#define MOELLER_TRUMBORE_DEFINE(P, PT, RT, VF, VI, LOAD, AS_I, AS_F, ABS)                                  \
typedef struct { VF det, uu, vv, tt, tol; VI ok; } P##Hit;                                                  \
/* Möller–Trumbore on rows p0, e1, e2: unnormalised barycentrics uu, vv and distance tt,   */               \
/* made positive with det; tol = tscale (|s|_1 + esc), esc the edges' size |e1|_1 + |e2|_1. */              \
inline P##Hit P##_front(__global const float* restrict pk, int k, RT ox, RT oy, RT oz, RT dx, RT dy, RT dz,  \
                        PT esc, VF tscale) {                                                                \
    const PT e1x = LOAD(pk, k, TRI_E1_X_ROW), e1y = LOAD(pk, k, TRI_E1_Y_ROW), e1z = LOAD(pk, k, TRI_E1_Z_ROW); \
    const PT e2x = LOAD(pk, k, TRI_E2_X_ROW), e2y = LOAD(pk, k, TRI_E2_Y_ROW), e2z = LOAD(pk, k, TRI_E2_Z_ROW); \
    const VF px = dy * e2z - dz * e2y;                                                                      \
    const VF py = dz * e2x - dx * e2z;                                                                      \
    const VF pz = dx * e2y - dy * e2x;                                                                      \
    const VF det = e1x * px + e1y * py + e1z * pz;                                                          \
    const VF sx = ox - LOAD(pk, k, TRI_V0_X_ROW);                                                           \
    const VF sy = oy - LOAD(pk, k, TRI_V0_Y_ROW);                                                           \
    const VF sz = oz - LOAD(pk, k, TRI_V0_Z_ROW);                                                           \
    const VF uu = sx * px + sy * py + sz * pz;                                                              \
    const VF qx = sy * e1z - sz * e1y;                                                                      \
    const VF qy = sz * e1x - sx * e1z;                                                                      \
    const VF qz = sx * e1y - sy * e1x;                                                                      \
    const VF vv = dx * qx + dy * qy + dz * qz;                                                              \
    const VF tt = e2x * qx + e2y * qy + e2z * qz;                                                           \
    const VI sgn = AS_I(det) & (VI)(BVH_EMPTY_REF);                                                         \
    P##Hit h;                                                                                               \
    h.det = AS_F(AS_I(det) ^ sgn);                                                                          \
    h.uu = AS_F(AS_I(uu) ^ sgn);                                                                            \
    h.vv = AS_F(AS_I(vv) ^ sgn);                                                                            \
    h.tt = AS_F(AS_I(tt) ^ sgn);                                                                            \
    h.tol = tscale * (ABS(sx) + ABS(sy) + ABS(sz) + esc);                                                   \
    return h;                                                                                               \
}                                                                                                           \
/* Triangle k: ok where the ray hits it at some t = tt / det > 0. dtol = |d|_1 TRI_TOL, */                  \
/* ddet = |d|_1 TRI_DET_EPS. */                                                                             \
inline P##Hit P##_tri(__global const float* restrict pk, int k, RT ox, RT oy, RT oz, RT dx, RT dy, RT dz,    \
                      RT dtol, RT ddet, PT esc) {                                                           \
    P##Hit h = P##_front(pk, k, ox, oy, oz, dx, dy, dz, esc, dtol * esc);                                   \
    h.ok = (h.uu >= -h.tol) & (h.vv >= -h.tol) & (h.uu + h.vv <= h.det + h.tol) &                           \
           (h.det > (ddet * esc) * esc) & (h.tt > 0.0f);                                                    \
    return h;                                                                                               \
}                                                                                                           \
/* Parallelogram k (geometry/parallelogram_intersector.cl): 0 <= u, v <= 1 with       */                    \
/* tol = |d|_1 tolk (|s|_1 + esc), tolk = TRI_TOL esc + dk; dsc = |d|_1.               */                    \
inline P##Hit P##_par(__global const float* restrict pk, int k, RT ox, RT oy, RT oz, RT dx, RT dy, RT dz,    \
                      RT dsc, RT ddet, PT esc, PT tolk) {                                                   \
    P##Hit h = P##_front(pk, k, ox, oy, oz, dx, dy, dz, esc, dsc * tolk);                                   \
    const VF dtl = h.det + h.tol;                                                                           \
    h.ok = (h.uu >= -h.tol) & (h.vv >= -h.tol) & (h.uu <= dtl) & (h.vv <= dtl) &                            \
           (h.det > (ddet * esc) * esc) & (h.tt > 0.0f);                                                    \
    return h;                                                                                               \
}

// |e1|_1 + |e2|_1 of the triangles (or parallelograms) of a packet, the scale of their tolerances.
inline PKF pk_edge_scales(__global const float* restrict pk) {
    return pk_abs(PK_LOAD(pk, TRI_E1_X_ROW)) + pk_abs(PK_LOAD(pk, TRI_E1_Y_ROW)) + pk_abs(PK_LOAD(pk, TRI_E1_Z_ROW)) +
           pk_abs(PK_LOAD(pk, TRI_E2_X_ROW)) + pk_abs(PK_LOAD(pk, TRI_E2_Y_ROW)) + pk_abs(PK_LOAD(pk, TRI_E2_Z_ROW));
}

// The per-ray instance: the packet's triangles in the lanes (k unused).
#define MT_PK_LOAD(pk, k, row) PK_LOAD(pk, row)
MOELLER_TRUMBORE_DEFINE(mt_pk, PKF, float, PKF, PKI, MT_PK_LOAD, PK_AS_I, PK_AS_F, pk_abs)

inline mt_pkHit tri_packet_test(__global const float* restrict pk, float3 o, float3 d, float dsc) {
    return mt_pk_tri(pk, 0, o.x, o.y, o.z, d.x, d.y, d.z, dsc * TRI_TOL, dsc * TRI_DET_EPS, pk_edge_scales(pk));
}

// The nearest lane of h that hits with t < t_max: false if none; else *best its t,
// *lane its lowest lane, *inv 1 / det there. The lanes' 1 / det is divided together
// with t (two independent vector divisions overlap) rather than once for the chosen
// lane at the end, where it waited on the whole min search: the same bits
// (correctly rounded either way). Where no later lane is nearer than the lowest lane
// that hits (one lane hits, as at most triangle packets' hits, or all hitting lanes are
// one primitive, as in a wall's packet, padded with duplicates by the builder), that lane
// is the answer and the min search is skipped: the same lane and t either way.
// The lanes are picked by permutes (pk_lane), not through memory.
inline bool mt_pk_nearest(const mt_pkHit* h, float t_max, float* best, int* lane, float* inv) {
    PKI ok = h->ok;
    if (!pk_any(ok)) return false;
    const PKF det = ok ? h->det : (PKF)(1.0f);
    const PKF th = h->tt / det;
    const PKF dl = (PKF)(1.0f) / det;
    ok &= th < (PKF)(t_max);
    const int bits = pk_bits(ok);
    if (!bits) return false;
    int l = __builtin_ctz(bits);
    float b = pk_lane(th, l);
    if (pk_any(ok & (th < (PKF)(b)))) {  // a later lane nearer: the min search
        const PKF tm = ok ? th : (PKF)(RAY_TMAX_F);
        b = pk_hmin(tm);
        l = pk_lowest_lane(tm == (PKF)(b));
    }
    *best = b;
    *lane = l;
    *inv = pk_lane(dl, l);
    return true;
}

// Whether any lane of h hits with 0 < t < t_max: tt < t_max det (det > 0 where ok), no
// division, as the packet traversal's any-hit test (integrators/packet_trace.cl).
inline bool mt_pk_any(const mt_pkHit* h, float t_max) {
    return pk_any(h->ok & (h->tt < (PKF)(t_max) * h->det));
}

// Closest hit among the packet's triangles with t < *t: updates *t, *u, *v, *prim.
inline bool tri_packet_closest(__global const float* restrict pk, float3 o, float3 d, float dsc,
                               float* t, float* u, float* v, int* prim) {
    const mt_pkHit h = tri_packet_test(pk, o, d, dsc);
    float best, inv;
    int lane;
    if (!mt_pk_nearest(&h, *t, &best, &lane, &inv)) return false;
    *t = best;
    *u = pk_lane(h.uu, lane) * inv;
    *v = pk_lane(h.vv, lane) * inv;
    *prim = as_int(pk[TRI_ID_ROW * GEOM_PACKET_W + lane]);
    return true;
}

// Any triangle of the packet hit with 0 < t < tmax.
inline bool tri_packet_any(__global const float* restrict pk, float3 o, float3 d, float dsc, float tmax) {
    const mt_pkHit h = tri_packet_test(pk, o, d, dsc);
    return mt_pk_any(&h, tmax);
}

#endif
