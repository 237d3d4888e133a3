// Ray–triangle intersection of a triangle that moves while the shutter is open.
//
// A moving triangle's vertices at the shutter's open and close are its two vertex sets; in
// between each vertex moves linearly (linear motion blur, as Embree's and Mitsuba's): at the
// ray's time u in [0, 1) the triangle is v0 + u dv0, e1 + u de1, e2 + u de2 (e1 = v1 - v0,
// e2 = v2 - v0; their linear interpolation is the vertices'). That triangle is tested by the
// static triangles' Möller–Trumbore (geometry/triangle_intersector_moeller.cl) with the same
// edge tolerance and degeneracy rule, so a moving closed mesh stays watertight as a still one.
//
// The triangle lives in the BVH's sphere tree, the tree of primitives with boxes of their own:
// its lane in a sphere packet is a record lane (radius < 0, NaN centre, the record's offset in
// the tolbase row; geometry/ellipsoid_intersector.cl dispatches on the record's kind word), its
// box the union of its boxes at both ends, which holds every vertex in between (each is a convex
// combination of its two ends), so the box is valid at every time of the shutter. The record
// (MTR_* words, kernels/layout/bvh.py: MOVING_TRIANGLE) carries the triangle's id: a hit
// reports it (prim >= 0) with its barycentrics (u, v), as a triangle of the triangle tree.
#ifndef GEOMETRY_MOVING_TRIANGLE_INTERSECTOR_CL
#define GEOMETRY_MOVING_TRIANGLE_INTERSECTOR_CL

#include "geometry/triangle_intersector_moeller.cl"

// MOVING_TRIANGLE_TEST_DEFINE(P, RT, ABS) defines P##_hit(record, ray, time, &bu, &bv): the hit
// distance (> 0 where the ray hits the triangle at its time; -1 where not) and the barycentrics
// of the hit (of v1 and v2). RT is the rays' type (float for one ray, lf for a packet of rays,
// each lane with its own time), ABS its absolute value.
#define MOVING_TRIANGLE_TEST_DEFINE(P, RT, ABS)                                                                 \
inline RT P##_hit(__global const float* restrict e, RT ox, RT oy, RT oz, RT dx, RT dy, RT dz, RT time,           \
                  RT* bu, RT* bv) {                                                                             \
    const RT v0x = e[MTR_V0_X_ROW] + time * e[MTR_DV0_X_ROW];                                                   \
    const RT v0y = e[MTR_V0_Y_ROW] + time * e[MTR_DV0_Y_ROW];                                                   \
    const RT v0z = e[MTR_V0_Z_ROW] + time * e[MTR_DV0_Z_ROW];                                                   \
    const RT e1x = e[MTR_E1_X_ROW] + time * e[MTR_DE1_X_ROW];                                                   \
    const RT e1y = e[MTR_E1_Y_ROW] + time * e[MTR_DE1_Y_ROW];                                                   \
    const RT e1z = e[MTR_E1_Z_ROW] + time * e[MTR_DE1_Z_ROW];                                                   \
    const RT e2x = e[MTR_E2_X_ROW] + time * e[MTR_DE2_X_ROW];                                                   \
    const RT e2y = e[MTR_E2_Y_ROW] + time * e[MTR_DE2_Y_ROW];                                                   \
    const RT e2z = e[MTR_E2_Z_ROW] + time * e[MTR_DE2_Z_ROW];                                                   \
    /* Möller–Trumbore as the static triangles' (MOELLER_TRUMBORE_DEFINE's _front and _tri) */                  \
    const RT px = dy * e2z - dz * e2y, py = dz * e2x - dx * e2z, pz = dx * e2y - dy * e2x;                      \
    const RT det0 = e1x * px + e1y * py + e1z * pz;                                                             \
    const RT sx = ox - v0x, sy = oy - v0y, sz = oz - v0z;                                                       \
    const RT uu0 = sx * px + sy * py + sz * pz;                                                                 \
    const RT qx = sy * e1z - sz * e1y, qy = sz * e1x - sx * e1z, qz = sx * e1y - sy * e1x;                      \
    const RT vv0 = dx * qx + dy * qy + dz * qz;                                                                 \
    const RT tt0 = e2x * qx + e2y * qy + e2z * qz;                                                              \
    const RT sg = det0 < 0.0f ? (RT)(-1.0f) : (RT)(1.0f);                                                       \
    const RT det = det0 * sg, uu = uu0 * sg, vv = vv0 * sg, tt = tt0 * sg;                                      \
    const RT dsc = ABS(dx) + ABS(dy) + ABS(dz);                                                                 \
    const RT esc = ABS(e1x) + ABS(e1y) + ABS(e1z) + ABS(e2x) + ABS(e2y) + ABS(e2z);                             \
    const RT tol = (dsc * TRI_TOL * esc) * (ABS(sx) + ABS(sy) + ABS(sz) + esc);                                 \
    const RT ok = (uu >= -tol) & (vv >= -tol) & (uu + vv <= det + tol) & (det > (dsc * TRI_DET_EPS * esc) * esc) \
                  & (tt > 0.0f) ? (RT)(1.0f) : (RT)(0.0f);                                                      \
    const RT inv = ok > 0.0f ? 1.0f / det : (RT)(0.0f);                                                         \
    *bu = uu * inv;                                                                                             \
    *bv = vv * inv;                                                                                             \
    return ok > 0.0f ? tt * inv : (RT)(-1.0f);                                                                  \
}

#define MTR_FABS(x) __builtin_fabsf(x)
MOVING_TRIANGLE_TEST_DEFINE(mtr_ray, float, MTR_FABS)

// The triangle id of a record lane's record e (a moving triangle's, prim >= 0), or, for the other
// record kinds (spheres), the sphere's prim -(id + 1) of sphere packet lane `sphere_id`.
inline int mtr_record_prim(__global const float* restrict e, int sphere_id) {
    return e[MTR_KIND_ROW] == (float)LANE_MOVING_TRIANGLE ? as_int(e[MTR_ID_ROW]) : -sphere_id - 1;
}

#endif
