// Ray–parallelogram intersection: one test for the two triangles a = (p0, p1, p2)
// and b = (p0, p2, p3) of a planar quad with p2 = p1 + p3 - p0 (rectangles, quads,
// box faces: worker/scene_compile.py, worker/geometry.py), stored as p0,
// e1 = p1 - p0, e2 = p3 - p0. The same Cramer's rule as the triangles'
// (geometry/triangle_intersector_moeller.cl) on
//   (-d  e1  e2) (t, u, v)^T = o - p0,   P = p0 + u e1 + v e2,
// with the parallelogram's edge conditions 0 <= u <= 1, 0 <= v <= 1 in place of
// u, v >= 0, u + v <= 1: four edge tests of the unnormalised uu = u det, vv = v det
// against -tol and det + tol.
//
// Watertightness, as for the triangles: each edge test is the Plücker product of
// the ray with the edge's line, exactly opposite to that of the face across the
// edge, computed with a rounding error below tol. The edges p0-p1 (vv = 0) and
// p0-p3 (uu = 0) are exactly those of triangles a and b. The far edges p1-p2
// (uu = det) and p3-p2 (vv = det) are taken through p0 + e1 and p0 + e2 with
// directions e2 and e1, i.e. through the implied corner p0 + e1 + e2, which
// differs from the stored float corner p2 by the closure error D = p1 + p3 - p0 - p2
// (float32 corners of a float64 parallelogram rarely close exactly). That moves
// their Plücker products by at most |d|_1 (|s|_1 + scale) |D|_1, so the tolerance
// gets the per-parallelogram slack dk = 2 |D|_1 (the builder's; 0 when the corners
// close exactly, as in the Cornell box):
//   tol = |d|_1 (TRI_TOL scale + dk) (|s|_1 + scale),  scale = |e1|_1 + |e2|_1.
// The builder only pairs triangles whose |D|_1 is at most 2^-20 scale
// (worker/geometry.py PAR_CLOSURE_TOL), so the slack stays within a few TRI_TOL.
//
// The hit reports the triangle it lies in, as if the two triangles had been
// tested: u >= v: triangle a, barycentrics of its vertices 1 and 2 (u - v, v);
// u < v: triangle b, (u, v - u).
#ifndef GEOMETRY_PARALLELOGRAM_CL
#define GEOMETRY_PARALLELOGRAM_CL

#include "core/ray.cl"
#include "geometry/bvh_layout.cl"
#include "geometry/triangle_intersector_moeller.cl"

// The test itself is mt_pk_par (geometry/triangle_intersector_moeller.cl), one text with
// the packet traversal's (integrators/packet_trace.cl).
inline mt_pkHit par_packet_test(__global const float* restrict pk, float3 o, float3 d, float dsc) {
    const PKF esc = pk_edge_scales(pk);
    const PKF tolk = TRI_TOL * esc + PK_LOAD(pk, PAR_DK_ROW);
    return mt_pk_par(pk, 0, o.x, o.y, o.z, d.x, d.y, d.z, dsc, dsc * TRI_DET_EPS, esc, tolk);
}

// Closest hit among the packet's parallelograms with t < *t: updates *t, and *u, *v,
// *prim as the hit triangle's (a or b).
inline bool par_packet_closest(__global const float* restrict pk, float3 o, float3 d, float dsc,
                               float* t, float* u, float* v, int* prim) {
    const mt_pkHit h = par_packet_test(pk, o, d, dsc);
    float best, inv;
    int lane;
    if (!mt_pk_nearest(&h, *t, &best, &lane, &inv)) return false;
    const float a = pk_lane(h.uu, lane), b = pk_lane(h.vv, lane);
    *t = best;
    if (b > a) {  // triangle b = (p0, p2, p3)
        *u = a * inv;
        *v = (b - a) * inv;
        *prim = as_int(pk[PAR_IDB_ROW * GEOM_PACKET_W + lane]);
    } else {      // triangle a = (p0, p1, p2)
        *u = (a - b) * inv;
        *v = b * inv;
        *prim = as_int(pk[PAR_IDA_ROW * GEOM_PACKET_W + lane]);
    }
    return true;
}

// Any parallelogram of the packet hit with 0 < t < tmax.
inline bool par_packet_any(__global const float* restrict pk, float3 o, float3 d, float dsc, float tmax) {
    const mt_pkHit h = par_packet_test(pk, o, d, dsc);
    return mt_pk_any(&h, tmax);
}

typedef struct { float t, u, v; int prim; int found; } ParLeafHit;

// The one-parallelogram instance of the test (lanes = one primitive, one ray: scalars), for
// a packet that holds a single parallelogram in all its lanes (the builder pads a packet with
// copies of its last primitive): a room's walls, each a leaf of its own. The same arithmetic
// per lane as mt_pk_par, so the same t, u, v and prim as the packet test's lane 0.
#define MT_ONE_LOAD(pk, k, row) ((pk)[(row) * GEOM_PACKET_W])
MOELLER_TRUMBORE_DEFINE(mt_one, float, float, float, int, MT_ONE_LOAD, as_int, as_float, __builtin_fabsf)

// Whether the packet at pk holds one parallelogram (its lanes 0 and 1 are the same one).
inline bool par_packet_single(__global const float* restrict pk) {
    __global const int* ida = (__global const int*)(pk + PAR_IDA_ROW * GEOM_PACKET_W);
    return ida[1] == ida[0];
}

// par_packet_closest for a packet of one parallelogram (par_packet_single), into *h (h->t:
// the closest hit so far). The per-ray walk tests a room's walls so (geometry/bvh_traverse.cl):
// +14-20 % on camera rays in the statue room, whose hits are 90 % walls (docs/benchmarks.md).
inline void par_single_closest(__global const float* restrict pk, float3 o, float3 d, float dsc, ParLeafHit* h) {
    const float esc = __builtin_fabsf(pk[TRI_E1_X_ROW * GEOM_PACKET_W]) + __builtin_fabsf(pk[TRI_E1_Y_ROW * GEOM_PACKET_W]) +
                      __builtin_fabsf(pk[TRI_E1_Z_ROW * GEOM_PACKET_W]) + __builtin_fabsf(pk[TRI_E2_X_ROW * GEOM_PACKET_W]) +
                      __builtin_fabsf(pk[TRI_E2_Y_ROW * GEOM_PACKET_W]) + __builtin_fabsf(pk[TRI_E2_Z_ROW * GEOM_PACKET_W]);
    const float tolk = TRI_TOL * esc + pk[PAR_DK_ROW * GEOM_PACKET_W];
    const mt_oneHit r = mt_one_par(pk, 0, o.x, o.y, o.z, d.x, d.y, d.z, dsc, dsc * TRI_DET_EPS, esc, tolk);
    if (!r.ok) return;
    const float t = r.tt / r.det;
    if (!(t < h->t)) return;
    const float inv = 1.0f / r.det;
    const float a = r.uu, b = r.vv;
    h->found = 1;
    h->t = t;
    if (b > a) {  // triangle b = (p0, p2, p3)
        h->u = a * inv;
        h->v = (b - a) * inv;
        h->prim = as_int(pk[PAR_IDB_ROW * GEOM_PACKET_W]);
    } else {      // triangle a = (p0, p1, p2)
        h->u = (a - b) * inv;
        h->v = b * inv;
        h->prim = as_int(pk[PAR_IDA_ROW * GEOM_PACKET_W]);
    }
}

// The closest hit among the npk parallelogram packets at pk with t < tmax (found = 0:
// none), for the per-ray traversal (geometry/bvh_traverse.cl). Not inlined and
// returning a value: inlined, or with pointers to the traversal's hit state, it made
// the traversal's triangle leaves ~9 % slower on incoherent rays (200k triangles), the
// state no longer kept in registers; this way triangle-only scenes run as before.
__attribute__((noinline)) ParLeafHit par_leaf_closest(__global const float* restrict pk, int npk, float3 o, float3 d,
                                                      float dsc, float tmax) {
    ParLeafHit h;
    h.t = tmax;
    h.u = h.v = 0.0f;
    h.prim = 0;
    h.found = 0;
    for (int i = 0; i < npk; ++i, pk += PAR_ROWS * GEOM_PACKET_W)
        h.found |= par_packet_closest(pk, o, d, dsc, &h.t, &h.u, &h.v, &h.prim);
    return h;
}

#endif
