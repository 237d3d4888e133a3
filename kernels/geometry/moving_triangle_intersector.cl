// Ray–triangle intersection of a triangle that moves while the shutter is open.
//
// A moving triangle's vertices at the shutter's K time steps are its K vertex sets; from one step to
// the next each vertex moves linearly (multi-segment linear motion blur, as Embree's). Each of its
// K - 1 segments is a record of its own with its time interval [t_lo, t_hi) over the shutter: a ray
// whose time u is outside it misses the segment at once; inside, at the segment's own time
// s = (u - t_lo) / (t_hi - t_lo) the triangle is v0 + s dv0, e1 + s de1, e2 + s de2 (e1 = v1 - v0,
// e2 = v2 - v0 at the segment's first step; their linear interpolation is the vertices'). With K = 2
// (t_lo 0, 1 / width 1) s is u itself, bit for bit. That triangle is tested by the
// static triangles' Möller–Trumbore (geometry/triangle_intersector_moeller.cl) with the same
// edge tolerance and degeneracy rule, so a moving closed mesh stays watertight as a still one.
//
// The triangle lives in the BVH's sphere tree, the tree of primitives with boxes of their own:
// its lane in a sphere packet is a record lane (radius < 0, NaN centre, the record's offset in
// the tolbase row; geometry/ellipsoid_intersector.cl dispatches on the record's kind word), its
// box the union of its boxes at the segment's two steps, which holds every vertex in between (each is a
// convex combination of its two steps), so the box is valid at every time of the segment. The record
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
inline RT P##_hit(__global const float* restrict e, RT ox, RT oy, RT oz, RT dx, RT dy, RT dz, RT ray_time,       \
                  RT* bu, RT* bv) {                                                                             \
    /* the segment's own time: (u - t_lo) / (t_hi - t_lo); outside [t_lo, t_hi) the ray misses it */          \
    const RT time = (ray_time - e[MTR_T_LO_ROW]) * e[MTR_T_INV_ROW];                                            \
    const RT within = ((ray_time >= e[MTR_T_LO_ROW]) & (ray_time < e[MTR_T_HI_ROW])) ? (RT)(1.0f) : (RT)(0.0f); \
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
    const RT ok = ((uu >= -tol) & (vv >= -tol) & (uu + vv <= det + tol) & (det > (dsc * TRI_DET_EPS * esc) * esc) \
                   & (tt > 0.0f) & (within > 0.0f)) ? (RT)(1.0f) : (RT)(0.0f);                                \
    const RT inv = ok > 0.0f ? 1.0f / det : (RT)(0.0f);                                                         \
    *bu = uu * inv;                                                                                             \
    *bv = vv * inv;                                                                                             \
    return ok > 0.0f ? tt * inv : (RT)(-1.0f);                                                                  \
}

#define MTR_FABS(x) __builtin_fabsf(x)
MOVING_TRIANGLE_TEST_DEFINE(mtr_ray, float, MTR_FABS)

// The triangle id of a record lane's record e (a moving triangle's, prim >= 0), or, for the other
// record kinds (spheres), the sphere's prim -(id + 1) of sphere packet lane `sphere_id`.
// A moving sphere's record names its sphere (its later time segments are lanes of their own).
inline int mtr_record_prim(__global const float* restrict e, int sphere_id) {
    const float kind = e[MTR_KIND_ROW];
    return kind == (float)LANE_MOVING_TRIANGLE ? as_int(e[MTR_ID_ROW])
           : kind == (float)LANE_MOVING_SPHERE ? -as_int(e[MSP_ID_ROW]) - 1
                                               : -sphere_id - 1;
}

#endif
