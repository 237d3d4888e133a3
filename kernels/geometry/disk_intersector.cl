// Ray–disk intersection: a flat disk (an ellipse under a non-uniform transform) of centre c,
// unit normal n and half-axes a, b: the points c + x a + y b with x^2 + y^2 <= 1.
//
// The plane first: t = n.(c - o) / n.d (a ray parallel to the plane, n.d = 0, misses), then
// the hit's disk coordinates x = gx.(p - c), y = gy.(p - c) with the dual vectors of a and b
// (gx.a = 1, gx.b = 0, gy.a = 0, gy.b = 1, both in the plane; worker/bvh/disks.py), and the
// inside test x^2 + y^2 <= 1. The disk is exact: no tessellation, no stray rim.
//
// A disk lives in the BVH's sphere tree as a record lane (as a moving triangle does:
// geometry/moving_triangle_intersector.cl), over the exact box of its ellipse. Its shading data
// are those of the triangle A = (c - a - b, c + a - b, c + a + b) of its bounding square
// (worker/scene_compile.py), whose id the record carries: a hit reports that triangle with its
// barycentrics (b1, b2) = ((x - y) / 2, (y + 1) / 2), affine over the whole square, so that the
// triangle's interpolated data (position, (u, v) = the local (x, y), the normal) are the disk's
// at every point of it, also where the barycentrics leave [0, 1] (the square's other half).
// A ray that leaves the disk from an origin offset off its surface meets the plane at t < 0
// and misses it, as for the triangles.
#ifndef GEOMETRY_DISK_INTERSECTOR_CL
#define GEOMETRY_DISK_INTERSECTOR_CL

#include "geometry/moving_triangle_intersector.cl"

// DISK_TEST_DEFINE(P, RT) defines P##_hit(record, ray, time, &bu, &bv): the hit distance (> 0 where the
// ray hits the disk; -1 where not) and the barycentrics of the hit in the record's triangle. RT is
// the rays' type (float for one ray, lf for a packet of rays, each lane with its own time).
//
// A record marked moving (DSK_MOVING_ROW: a segment of a disk that moves while the shutter is open, MDK_*
// words) has its centre and half-axes linear over the segment, c(s) = c0 + s dc, a(s), b(s) likewise, as its
// bounding square's triangles would move (worker/motion_blur.py: moving_disks): a ray at time u outside the
// segment's [t_lo, t_hi) misses it; inside, at the segment's own time s = (u - t_lo) / (t_hi - t_lo), the plane's
// normal is n = a(s) x b(s) (not unit: the plane test and the duals need none) and the dual vectors are
// gx = (b x n) / n.n, gy = (n x a) / n.n. The union of the segment's boxes at its two steps bounds it in between:
// along axis i the disk's support c_i(s) +- sqrt(a_i(s)^2 + b_i(s)^2) is a norm of an affine function of s,
// convex (worker/bvh/disks.py: Disks.boxes).
#define DISK_TEST_DEFINE(P, RT)                                                                                 \
inline RT P##_hit(__global const float* restrict e, RT ox, RT oy, RT oz, RT dx, RT dy, RT dz, RT ray_time,      \
                  RT* bu, RT* bv) {                                                                             \
    RT nx = e[DSK_N_X_ROW], ny = e[DSK_N_Y_ROW], nz = e[DSK_N_Z_ROW];                                           \
    RT cx = e[DSK_C_X_ROW], cy = e[DSK_C_Y_ROW], cz = e[DSK_C_Z_ROW];                                           \
    RT gxx = e[DSK_GX_X_ROW], gxy = e[DSK_GX_Y_ROW], gxz = e[DSK_GX_Z_ROW];                                     \
    RT gyx = e[DSK_GY_X_ROW], gyy = e[DSK_GY_Y_ROW], gyz = e[DSK_GY_Z_ROW];                                     \
    RT within = (RT)(1.0f);                                                                                     \
    if (e[DSK_MOVING_ROW] != 0.0f) { /* (uniform over the packet: one record) */                                \
        const RT s = (ray_time - e[MDK_T_LO_ROW]) * e[MDK_T_INV_ROW];                                           \
        within = ((ray_time >= e[MDK_T_LO_ROW]) & (ray_time < e[MDK_T_HI_ROW])) ? (RT)(1.0f) : (RT)(0.0f);      \
        cx = e[MDK_C0_X_ROW] + s * e[MDK_DC_X_ROW], cy = e[MDK_C0_Y_ROW] + s * e[MDK_DC_Y_ROW];                 \
        cz = e[MDK_C0_Z_ROW] + s * e[MDK_DC_Z_ROW];                                                             \
        const RT ax = e[MDK_A0_X_ROW] + s * e[MDK_DA_X_ROW], ay = e[MDK_A0_Y_ROW] + s * e[MDK_DA_Y_ROW];        \
        const RT az = e[MDK_A0_Z_ROW] + s * e[MDK_DA_Z_ROW];                                                    \
        const RT bx = e[MDK_B0_X_ROW] + s * e[MDK_DB_X_ROW], by = e[MDK_B0_Y_ROW] + s * e[MDK_DB_Y_ROW];        \
        const RT bz = e[MDK_B0_Z_ROW] + s * e[MDK_DB_Z_ROW];                                                    \
        nx = ay * bz - az * by, ny = az * bx - ax * bz, nz = ax * by - ay * bx;                                 \
        const RT nn = nx * nx + ny * ny + nz * nz;                                                              \
        const RT inv = nn > 0.0f ? 1.0f / nn : (RT)(0.0f);                                                      \
        gxx = (by * nz - bz * ny) * inv, gxy = (bz * nx - bx * nz) * inv, gxz = (bx * ny - by * nx) * inv;      \
        gyx = (ny * az - nz * ay) * inv, gyy = (nz * ax - nx * az) * inv, gyz = (nx * ay - ny * ax) * inv;      \
        within = nn > 0.0f ? within : (RT)(0.0f);                                                               \
    }                                                                                                           \
    const RT qx = cx - ox, qy = cy - oy, qz = cz - oz; /* c - o */                                              \
    const RT den = dx * nx + dy * ny + dz * nz;                                                                 \
    const RT num = qx * nx + qy * ny + qz * nz;                                                                 \
    const RT t = num / (den != 0.0f ? den : (RT)(1.0f));                                                        \
    const RT px = t * dx - qx, py = t * dy - qy, pz = t * dz - qz; /* p - c */                                  \
    const RT x = px * gxx + py * gxy + pz * gxz;                                                                \
    const RT y = px * gyx + py * gyy + pz * gyz;                                                                \
    const RT ok = ((den != 0.0f) & (t > 0.0f) & (x * x + y * y <= 1.0f) & (within > 0.0f)) ? (RT)(1.0f) : (RT)(0.0f); \
    *bu = 0.5f * (x - y);                                                                                       \
    *bv = 0.5f * (y + 1.0f);                                                                                    \
    return ok > 0.0f ? t : (RT)(-1.0f);                                                                         \
}

DISK_TEST_DEFINE(dsk_ray, float)

// The primitive a record lane's hit reports: a disk's or a moving triangle's triangle (prim >= 0),
// or, for the sphere records (ellipsoids, moving spheres), the sphere -(id + 1) of the packet lane's id.
inline int record_lane_prim(__global const float* restrict e, int sphere_id) {
    return e[DSK_KIND_ROW] == (float)LANE_DISK ? as_int(e[DSK_ID_ROW]) : mtr_record_prim(e, sphere_id);
}

#endif
