// Ray and hit records shared by the intersection core and every integrator.
#ifndef CORE_RAY_CL
#define CORE_RAY_CL

#include "core/math.cl"

typedef struct {
    float3 o;      // origin
    float3 d;      // direction (not necessarily unit length)
    float tmax;    // segment end, in units of |d|
} Ray;

// prim >= 0: triangle index in the order the host gave them;
// prim <  0: sphere index -(prim + 1). u, v: barycentrics of vertices 1 and 2
// for triangles (point = (1-u-v) p0 + u p1 + v p2); unused for spheres.
typedef struct {
    float t;
    float u;
    float v;
    int prim;
} Hit;

#define HIT_IS_SPHERE(h) ((h).prim < 0)
#define HIT_SPHERE_INDEX(h) (-(h).prim - 1)

#endif
