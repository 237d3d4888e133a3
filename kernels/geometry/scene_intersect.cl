// The intersection core every integrator includes.
//
//   __kernel void k(GEOMETRY_PARAMS, __global ... other) {
//       const SceneGeometry g = scene_geometry(GEOMETRY_PARAMS_ARGS);
//       ... scene_intersect(&g, &ray, &hit) ... scene_occluded(&g, &ray) ...
//   }
// and on the host: kernel(queue, gsize, lsize, *device_geometry.kernel_args, ...).
//
// scene_intersect: closest hit with 0 < t < ray->tmax (t in units of |d|, d need
//   not be unit length). On a hit fills *hit: t; prim >= 0 the triangle's index in
//   the order given to GeometryBuffers.build, prim < 0 the sphere -(prim + 1);
//   u, v the barycentrics of vertices 1 and 2 (triangles; 0 for spheres).
//   On a miss returns false and leaves *hit as it was.
// scene_occluded: whether anything is hit with 0 < t < ray->tmax.
// Both accept any t > 0: callers offset origins off surfaces. A ray that starts
// on a sphere (within rounding) does not hit that sphere where it starts.
// Empty scenes (no triangles and/or no spheres) are fine.
#ifndef GEOMETRY_SCENE_INTERSECT_CL
#define GEOMETRY_SCENE_INTERSECT_CL

#include "core/ray.cl"
#include "geometry/bvh_traverse.cl"

typedef struct {
    __global const float* nodes;
    __global const float* prims;
    int root;
    int n_triangles;
    int n_spheres;
} SceneGeometry;

// GEOMETRY_PARAMS (kernels/layout/kernel_args.py) as one value
inline SceneGeometry scene_geometry(GEOMETRY_PARAMS) {
    SceneGeometry g;
    g.nodes = geom_nodes;
    g.prims = geom_prims;
    g.root = geom_root;
    g.n_triangles = geom_n_triangles;
    g.n_spheres = geom_n_spheres;
    return g;
}

inline bool scene_intersect(const SceneGeometry* g, const Ray* ray, Hit* hit) {
    return bvh_closest(g->nodes, g->prims, g->root, ray->o, ray->d, ray->tmax, hit);
}

inline bool scene_occluded(const SceneGeometry* g, const Ray* ray) {
    return bvh_occluded(g->nodes, g->prims, g->root, ray->o, ray->d, ray->tmax);
}

#endif
