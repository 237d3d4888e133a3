// Batch ray queries over a scene (tests, benchmarks, tools): one work-item per ray.
// rays: origin.xyz + tmax in org[i].w, direction.xyz in dir[i].
#include "geometry/scene_intersect.cl"

inline Ray trace_rays_load(__global const float4* restrict org, __global const float4* restrict dir, int i) {
    const float4 a = org[i];
    Ray r;
    r.o = a.xyz;
    r.d = dir[i].xyz;
    r.tmax = a.w;
    return r;
}

__kernel void trace_closest(GEOMETRY_PARAMS, __global const float4* restrict org, __global const float4* restrict dir,
                            int n, __global float4* restrict out) {
    const int i = get_global_id(0);
    if (i >= n) return;
    const SceneGeometry g = scene_geometry(GEOMETRY_PARAMS_ARGS);
    Ray r = trace_rays_load(org, dir, i);
    Hit h;
    h.t = -1.0f;
    h.u = 0.0f;
    h.v = 0.0f;
    h.prim = 0;
    const bool hit = scene_intersect(&g, &r, &h);
    // miss: t = -1, prim bits = INT_MIN
    out[i] = hit ? (float4)(h.t, h.u, h.v, as_float(h.prim)) : (float4)(-1.0f, 0.0f, 0.0f, as_float(BVH_EMPTY_REF));
}

__kernel void trace_occluded(GEOMETRY_PARAMS, __global const float4* restrict org, __global const float4* restrict dir,
                             int n, __global int* restrict out) {
    const int i = get_global_id(0);
    if (i >= n) return;
    const SceneGeometry g = scene_geometry(GEOMETRY_PARAMS_ARGS);
    Ray r = trace_rays_load(org, dir, i);
    out[i] = scene_occluded(&g, &r) ? 1 : 0;
}
