// What the traversal does per ray (bench/rays.py --count): the closest-hit and any-hit
// walks of geometry/bvh_traverse.cl over a batch of rays (trace_rays.cl's layout:
// origin.xyz + tmax, direction.xyz), each ray's BvhCount written as an int4
// (nodes tested, children entered, leaves visited, leaf packets tested).
// Only built with -DBVH_COUNT: the counters are never in the renderers' programs.
#ifndef BVH_COUNT
#error "trace_counts.cl is the counting build: compile it with -DBVH_COUNT"
#endif
#include "geometry/scene_intersect.cl"

inline int4 trace_counts_of(BvhCount c) { return (int4)(c.nodes, c.entered, c.leaves, c.packets); }

__kernel void count_closest(GEOMETRY_PARAMS, __global const float4* restrict org, __global const float4* restrict dir,
                            int n, __global int4* restrict out) {
    const int i = get_global_id(0);
    if (i >= n) return;
    const SceneGeometry g = scene_geometry(GEOMETRY_PARAMS_ARGS);
    BvhWalk w;
    if (bvh_walk_begin(&w, g.root, org[i].xyz, dir[i].xyz, org[i].w, 0.0f))
        while (bvh_walk_step(g.nodes, g.prims, &w)) {
        }
    out[i] = trace_counts_of(w.count);
}

__kernel void count_occluded(GEOMETRY_PARAMS, __global const float4* restrict org, __global const float4* restrict dir,
                             int n, __global int4* restrict out) {
    const int i = get_global_id(0);
    if (i >= n) return;
    const SceneGeometry g = scene_geometry(GEOMETRY_PARAMS_ARGS);
    BvhCount c;
    c.nodes = c.entered = c.leaves = c.packets = 0;
    bvh_occluded_walk(g.nodes, g.prims, g.root, org[i].xyz, dir[i].xyz, org[i].w, 0.0f, &c);
    out[i] = trace_counts_of(c);
}
