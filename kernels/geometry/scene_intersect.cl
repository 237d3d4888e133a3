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
// scene_intersect_at / scene_occluded_at: the same at a time over an open shutter (moving
//   shapes where they are then: geometry/bvh_traverse.cl bvh_closest_at); time 0 is the plain ones.
// Both accept any t > 0: callers offset origins off surfaces. A ray that starts
// on a sphere (within rounding) does not hit that sphere where it starts.
// Empty scenes (no triangles and/or no spheres) are fine.
// Built with -DGEOM_ALPHA_MASKS, both skip cut-out hits (geometry/alpha_mask.cl).
#ifndef GEOMETRY_SCENE_INTERSECT_CL
#define GEOMETRY_SCENE_INTERSECT_CL

#include "core/ray.cl"
#include "geometry/bvh_traverse.cl"
#ifdef GEOM_ALPHA_MASKS
#include "geometry/alpha_mask.cl"
#endif

typedef struct {
    __global const float* nodes;
    __global const float* prims;
#ifdef GEOM_ALPHA_MASKS
    __global const float* masks;
#endif
    int root;
    int n_triangles;
    int n_spheres;
} SceneGeometry;

// GEOMETRY_PARAMS (kernels/layout/kernel_args.py) as one value
inline SceneGeometry scene_geometry(GEOMETRY_PARAMS) {
    SceneGeometry g;
    g.nodes = geom_nodes;
    g.prims = geom_prims;
#ifdef GEOM_ALPHA_MASKS
    g.masks = geom_masks;
#endif
    g.root = geom_root;
    g.n_triangles = geom_n_triangles;
    g.n_spheres = geom_n_spheres;
    return g;
}

#ifdef GEOM_ALPHA_MASKS
// The closest hit that is not cut out, with 0 < t < tmax (a miss: false, *hit untouched).
inline bool scene_closest_opaque(const SceneGeometry* g, float3 o, float3 d, float tmax, float time, Hit* hit) {
    float t0 = 0.0f;  // where this pass starts along o + t d
    for (int layer = 0; layer < ALPHA_MAX_LAYERS; ++layer) {
        Hit h;
        if (!bvh_closest_at(g->nodes, g->prims, g->root, o + d * t0, d, tmax - t0, time, &h)) return false;
        h.t += t0;
        if (!alpha_cut(g->masks, g->n_triangles, g->n_spheres, h.prim, h.u, h.v, o + d * h.t)) {
            *hit = h;
            return true;
        }
        t0 = alpha_step(o, d, h.t);
        if (!(t0 < tmax)) return false;
    }
    return false;
}
#endif

inline bool scene_intersect_at(const SceneGeometry* g, const Ray* ray, float time, Hit* hit) {
#ifdef GEOM_ALPHA_MASKS
    return scene_closest_opaque(g, ray->o, ray->d, ray->tmax, time, hit);
#else
    return bvh_closest_at(g->nodes, g->prims, g->root, ray->o, ray->d, ray->tmax, time, hit);
#endif
}

inline bool scene_occluded_at(const SceneGeometry* g, const Ray* ray, float time) {
#ifdef GEOM_ALPHA_MASKS
    if (!bvh_occluded_at(g->nodes, g->prims, g->root, ray->o, ray->d, ray->tmax, time)) return false;
    Hit h;  // something is in the way: is it all cut out?
    return scene_closest_opaque(g, ray->o, ray->d, ray->tmax, time, &h);
#else
    return bvh_occluded_at(g->nodes, g->prims, g->root, ray->o, ray->d, ray->tmax, time);
#endif
}

inline bool scene_intersect(const SceneGeometry* g, const Ray* ray, Hit* hit) { return scene_intersect_at(g, ray, 0.0f, hit); }

inline bool scene_occluded(const SceneGeometry* g, const Ray* ray) { return scene_occluded_at(g, ray, 0.0f); }

#endif
