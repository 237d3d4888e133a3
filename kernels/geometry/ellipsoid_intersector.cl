// Ray–ellipsoid intersection: a sphere under a non-uniform (affine) transform.
//
// The ellipsoid is x = c + A u with |u| = 1 (A: the shape's 3x3 transform times the
// radius). In object space the ray is o' = A^-1 (o - c), d' = A^-1 d; it meets the
// unit sphere |o' + t d'|^2 = 1 at the same t as the world ray meets the ellipsoid
// (an affine map keeps the ray parameter), so the sphere's robust quadratic
// (geometry/sphere_intersector.cl, with centre 0 and radius 1) solves it. The world
// normal is the inverse transpose applied to the object normal: n = A^-T u
// (the gradient of |A^-1 (x - c)|^2), returned octahedral-encoded in the hit's
// (u, v), which spheres leave unused (scene/scene_data.cl decodes it).
//
// The record (ELL_* words, kernels/layout/bvh.py) is reached from a sphere lane
// marked radius < 0, whose tolbase row holds the record's offset from the packet.
// Uniform spheres pay one test per packet for it (sph_packet_closest / _any).
//
// A sphere (or an ellipsoid: MEL_* words) that moves while the shutter is open is K - 1 record lanes (MSP_* words,
// kind LANE_MOVING_SPHERE), one per segment between the shutter's K time steps: a ray at time u
// (BvhRay.time, [0, 1) over the shutter) outside the segment's [t_lo, t_hi) misses it at once;
// inside, its centre and radius are interpolated linearly between the segment's two steps, and its
// box in the tree is the union of its boxes at both, which bounds it in between. The record names
// its sphere (the later segments are lanes appended to the sphere tree).
//
// A triangle that moves while the shutter is open is a record lane too (MTR_* words, kind
// LANE_MOVING_TRIANGLE; geometry/moving_triangle_intersector.cl): its hit reports the triangle's
// id and barycentrics instead of a sphere and a normal; so does a disk's (kind LANE_DISK;
// geometry/disk_intersector.cl).
#ifndef GEOMETRY_ELLIPSOID_INTERSECTOR_CL
#define GEOMETRY_ELLIPSOID_INTERSECTOR_CL

#include "geometry/moving_triangle_intersector.cl"
#include "geometry/disk_intersector.cl"

// ELLIPSOID_TEST_DEFINE(P, RT, ABS, SQRT, MIN) defines P##_hit(record, ray, &nu, &nv): the
// hit distance (> 0 where the ray hits; -1 where not) and the octahedral world normal.
// RT is the rays' type (float for one ray, lf for a packet of rays), ABS, SQRT, MIN its
// absolute value, square root of the non-negative part and minimum.
#define ELLIPSOID_TEST_DEFINE(P, RT, ABS, SQRT, MIN)                                                           \
inline RT P##_hit(__global const float* restrict e, RT ox, RT oy, RT oz, RT dx, RT dy, RT dz, RT* nu, RT* nv) { \
    const float m00 = e[ELL_M00_ROW], m01 = e[ELL_M01_ROW], m02 = e[ELL_M02_ROW];                              \
    const float m10 = e[ELL_M10_ROW], m11 = e[ELL_M11_ROW], m12 = e[ELL_M12_ROW];                              \
    const float m20 = e[ELL_M20_ROW], m21 = e[ELL_M21_ROW], m22 = e[ELL_M22_ROW];                              \
    const RT px = ox - e[ELL_C_X_ROW], py = oy - e[ELL_C_Y_ROW], pz = oz - e[ELL_C_Z_ROW];                      \
    const RT fx = m00 * px + m01 * py + m02 * pz, fy = m10 * px + m11 * py + m12 * pz;                         \
    const RT fz = m20 * px + m21 * py + m22 * pz;                                                              \
    const RT gx = m00 * dx + m01 * dy + m02 * dz, gy = m10 * dx + m11 * dy + m12 * dz;                         \
    const RT gz = m20 * dx + m21 * dy + m22 * dz;                                                              \
    const RT a = gx * gx + gy * gy + gz * gz;                                                                  \
    const RT inva = a > 0.0f ? 1.0f / a : (RT)(0.0f);                                                          \
    const RT b = fx * gx + fy * gy + fz * gz;                                                                  \
    const RT kk = b * inva;                                                                                    \
    const RT lx = fx - kk * gx, ly = fy - kk * gy, lz = fz - kk * gz;                                          \
    const RT disc = a * (1.0f - (lx * lx + ly * ly + lz * lz));                                                \
    const RT ff = fx * fx + fy * fy + fz * fz;                                                                 \
    const RT c0 = ff - 1.0f;                                                                                   \
    const RT tol = SPH_TOL * (ff + e[ELL_TOLBASE_ROW]);                                                        \
    const RT sq = SQRT(disc);                                                                                  \
    const RT qq = b < 0.0f ? sq - b : -(b + sq);                                                               \
    const RT t0 = c0 / (qq == 0.0f ? (RT)(1.0f) : qq);                                                         \
    const RT t1 = qq * inva;                                                                                   \
    RT t = c0 > tol ? MIN(t0, t1) : (b < 0.0f ? t1 : (c0 < -tol ? t0 : (RT)(-1.0f)));                          \
    t = ((disc >= 0.0f) & (a > 0.0f)) ? t : (RT)(-1.0f);                                                       \
    /* the object point u = f + t g, its world normal A^-T u, octahedral */                                    \
    const RT ux = fx + t * gx, uy = fy + t * gy, uz = fz + t * gz;                                             \
    const RT wx = m00 * ux + m10 * uy + m20 * uz, wy = m01 * ux + m11 * uy + m21 * uz;                         \
    const RT wz = m02 * ux + m12 * uy + m22 * uz;                                                              \
    ELL_OCTAHEDRAL(RT, ABS, wx, wy, wz, nu, nv);                                                               \
    return t;                                                                                                  \
}

// The octahedral encoding of the direction (wx, wy, wz) into *nu, *nv (decoded in scene/scene_data.cl).
#define ELL_OCTAHEDRAL(RT, ABS, wx, wy, wz, nu, nv)                                                            \
    {                                                                                                          \
        const RT l1_ = ABS(wx) + ABS(wy) + ABS(wz);                                                            \
        const RT il_ = l1_ > 0.0f ? 1.0f / l1_ : (RT)(0.0f);                                                   \
        const RT ex_ = (wx) * il_, ey_ = (wy) * il_;                                                           \
        const RT sx_ = ex_ >= 0.0f ? (RT)(1.0f) : (RT)(-1.0f), sy_ = ey_ >= 0.0f ? (RT)(1.0f) : (RT)(-1.0f);   \
        *(nu) = (wz) >= 0.0f ? ex_ : (1.0f - ABS(ey_)) * sx_;                                                  \
        *(nv) = (wz) >= 0.0f ? ey_ : (1.0f - ABS(ex_)) * sy_;                                                  \
    }

// MOVING_SPHERE_TEST_DEFINE(P, RT, ABS, SQRT, MIN) defines P##_hit(record, ray, time, &nu, &nv): a segment of a
// sphere whose centre and radius move linearly over it (time in [0, 1): the shutter's open to close), tested at the
// ray's time with the sphere's own quadratic and rules; the outward normal octahedral in (nu, nv). A record marked
// mapped (MSP_MAPPED_ROW: a moving ellipsoid, MEL_* words) has its map A (x = c + A u, |u| = 1) linear over the
// segment too, A(s) = A0 + s dA, as its triangles would move: the ray goes to the unit sphere's space at its time by
// A(s)^-1 (by cofactors), as a still ellipsoid's does, and the normal back by A(s)^-T. The union of the segment's
// boxes at its two steps bounds it in between: its centre is linear, and the box's half size along axis i,
// |A(s)^T e_i|, is convex in s.
#define MOVING_SPHERE_TEST_DEFINE(P, RT, ABS, SQRT, MIN)                                                       \
inline RT P##_hit(__global const float* restrict e, RT ox, RT oy, RT oz, RT dx, RT dy, RT dz, RT ray_time,     \
                  RT* nu, RT* nv) {                                                                            \
    /* the segment's own time (as a moving triangle's: geometry/moving_triangle_intersector.cl) */            \
    const RT time = (ray_time - e[MSP_T_LO_ROW]) * e[MSP_T_INV_ROW];                                           \
    const RT within = ((ray_time >= e[MSP_T_LO_ROW]) & (ray_time < e[MSP_T_HI_ROW])) ? (RT)(1.0f) : (RT)(0.0f);  \
    RT fx = ox - (e[MSP_C_X_ROW] + time * e[MSP_D_X_ROW]);                                                     \
    RT fy = oy - (e[MSP_C_Y_ROW] + time * e[MSP_D_Y_ROW]);                                                     \
    RT fz = oz - (e[MSP_C_Z_ROW] + time * e[MSP_D_Z_ROW]);                                                     \
    RT r = e[MSP_R0_ROW] + time * (e[MSP_R1_ROW] - e[MSP_R0_ROW]);                                             \
    RT gx = dx, gy = dy, gz = dz;                                                                              \
    RT i00 = 1.0f, i01 = 0.0f, i02 = 0.0f, i10 = 0.0f, i11 = 1.0f, i12 = 0.0f, i20 = 0.0f, i21 = 0.0f;         \
    RT i22 = 1.0f;                                                                                             \
    const bool mapped = e[MSP_MAPPED_ROW] != 0.0f;                                                             \
    if (mapped) {                                                                                              \
        MEL_INVERSE_AT(RT, e, time, i00, i01, i02, i10, i11, i12, i20, i21, i22);                              \
        const RT px = fx, py = fy, pz = fz;                                                                    \
        fx = i00 * px + i01 * py + i02 * pz, fy = i10 * px + i11 * py + i12 * pz;                              \
        fz = i20 * px + i21 * py + i22 * pz;                                                                   \
        gx = i00 * dx + i01 * dy + i02 * dz, gy = i10 * dx + i11 * dy + i12 * dz;                              \
        gz = i20 * dx + i21 * dy + i22 * dz;                                                                   \
        r = (RT)(1.0f);                                                                                        \
    }                                                                                                          \
    const RT a = gx * gx + gy * gy + gz * gz;                                                                  \
    const RT inva = a > 0.0f ? 1.0f / a : (RT)(0.0f);                                                          \
    const RT b = fx * gx + fy * gy + fz * gz;                                                                  \
    const RT kk = b * inva;                                                                                    \
    const RT lx = fx - kk * gx, ly = fy - kk * gy, lz = fz - kk * gz;                                          \
    const RT disc = a * (r * r - (lx * lx + ly * ly + lz * lz));                                               \
    const RT ff = fx * fx + fy * fy + fz * fz;                                                                 \
    const RT c0 = ff - r * r;                                                                                  \
    const RT tol = SPH_TOL * (ff + e[MSP_TOLBASE_ROW]);                                                        \
    const RT sq = SQRT(disc);                                                                                  \
    const RT qq = b < 0.0f ? sq - b : -(b + sq);                                                               \
    const RT t0 = c0 / (qq == 0.0f ? (RT)(1.0f) : qq);                                                         \
    const RT t1 = qq * inva;                                                                                   \
    RT t = c0 > tol ? MIN(t0, t1) : (b < 0.0f ? t1 : (c0 < -tol ? t0 : (RT)(-1.0f)));                          \
    t = ((disc >= 0.0f) & (a > 0.0f) & (within > 0.0f)) ? t : (RT)(-1.0f);                                    \
    const RT ux = fx + t * gx, uy = fy + t * gy, uz = fz + t * gz;                                             \
    /* the world normal: u itself for a sphere, A^-T u for an ellipsoid */                                    \
    const RT wx = mapped ? i00 * ux + i10 * uy + i20 * uz : ux;                                                \
    const RT wy = mapped ? i01 * ux + i11 * uy + i21 * uz : uy;                                                \
    const RT wz = mapped ? i02 * ux + i12 * uy + i22 * uz : uz;                                                \
    ELL_OCTAHEDRAL(RT, ABS, wx, wy, wz, nu, nv);                                                               \
    return t;                                                                                                  \
}

// MEL_INVERSE_AT(RT, e, s, i00 .. i22): the inverse of a moving ellipsoid's map A(s) = A0 + s dA (MEL_* words) at its
// segment's time s, by cofactors (adj(A) / det A; a singular map gives infinities, whose ray misses).
#define MEL_INVERSE_AT(RT, e, s, i00, i01, i02, i10, i11, i12, i20, i21, i22)                                  \
    {                                                                                                          \
        const RT a00 = e[MEL_A00_ROW] + (s) * e[MEL_DA00_ROW], a01 = e[MEL_A01_ROW] + (s) * e[MEL_DA01_ROW];   \
        const RT a02 = e[MEL_A02_ROW] + (s) * e[MEL_DA02_ROW], a10 = e[MEL_A10_ROW] + (s) * e[MEL_DA10_ROW];   \
        const RT a11 = e[MEL_A11_ROW] + (s) * e[MEL_DA11_ROW], a12 = e[MEL_A12_ROW] + (s) * e[MEL_DA12_ROW];   \
        const RT a20 = e[MEL_A20_ROW] + (s) * e[MEL_DA20_ROW], a21 = e[MEL_A21_ROW] + (s) * e[MEL_DA21_ROW];   \
        const RT a22 = e[MEL_A22_ROW] + (s) * e[MEL_DA22_ROW];                                                 \
        const RT k00 = a11 * a22 - a12 * a21, k01 = a12 * a20 - a10 * a22, k02 = a10 * a21 - a11 * a20;        \
        const RT idet = 1.0f / (a00 * k00 + a01 * k01 + a02 * k02);                                            \
        i00 = k00 * idet, i10 = k01 * idet, i20 = k02 * idet;                                                  \
        i01 = (a02 * a21 - a01 * a22) * idet, i11 = (a00 * a22 - a02 * a20) * idet;                            \
        i21 = (a01 * a20 - a00 * a21) * idet, i02 = (a01 * a12 - a02 * a11) * idet;                            \
        i12 = (a02 * a10 - a00 * a12) * idet, i22 = (a00 * a11 - a01 * a10) * idet;                            \
    }

#define ELL_FABS(x) __builtin_fabsf(x)
#define ELL_SQRT(x) __builtin_sqrtf((x) > 0.0f ? (x) : 0.0f)
#define ELL_MIN(a, b) ((a) < (b) ? (a) : (b))
ELLIPSOID_TEST_DEFINE(ell_ray, float, ELL_FABS, ELL_SQRT, ELL_MIN)
MOVING_SPHERE_TEST_DEFINE(msp_ray, float, ELL_FABS, ELL_SQRT, ELL_MIN)

// The record of lane `lane` of sphere packet pk (an ellipsoid lane: radius < 0).
#define ELL_RECORD(pk, lane) ((pk) + as_int((pk)[SPH_TOLBASE_ROW * GEOM_PACKET_W + (lane)]))

// The ellipsoid lanes of sphere packet pk against one ray: the closest hit with t < *t
// (updates *t, *prim and the octahedral normal *u, *v), or, any != 0, whether one is hit.
inline bool ell_packet_hit(__global const float* restrict pk, float3 o, float3 d, float time, float* t, int* prim, float* u,
                           float* v, const int any) {
    bool found = false;
    for (int lane = 0; lane < GEOM_PACKET_W; ++lane) {
        if (!(pk[SPH_RADIUS_ROW * GEOM_PACKET_W + lane] < 0.0f)) continue;
        float nu, nv;
        __global const float* restrict e = ELL_RECORD(pk, lane);
        const float kind = e[ELL_KIND_ROW];
        const float th = kind == (float)LANE_MOVING_SPHERE     ? msp_ray_hit(e, o.x, o.y, o.z, d.x, d.y, d.z, time, &nu, &nv)
                         : kind == (float)LANE_MOVING_TRIANGLE ? mtr_ray_hit(e, o.x, o.y, o.z, d.x, d.y, d.z, time, &nu, &nv)
                         : kind == (float)LANE_DISK            ? dsk_ray_hit(e, o.x, o.y, o.z, d.x, d.y, d.z, time, &nu, &nv)
                                                               : ell_ray_hit(e, o.x, o.y, o.z, d.x, d.y, d.z, &nu, &nv);
        if (th > 0.0f && th < *t) {
            found = true;
            if (any) return true;
            *t = th;
            *u = nu;
            *v = nv;
            *prim = record_lane_prim(e, as_int(pk[SPH_ID_ROW * GEOM_PACKET_W + lane]));
        }
    }
    return found;
}

#endif
