// The photon pass: each work-item emits one photon from the lights and follows it
// through the scene with the path tracer's BSDF sampling and Russian roulette,
// storing it at every non-specular hit after the first (direct light is computed
// by next-event estimation in the gather pass, so only indirect and caustic
// photons are kept). Photon i of pass p draws the random numbers keyed by
// (seed, p, i, dimension): a chunk of photons is deterministic wherever it runs.
//
// Importance transport differs from radiance transport in one place: refraction
// conserves a photon's power (no 1/eta^2 factor).
//
// Motion blur (an open camera.shutter): a pass has one time over the shutter (`time`, 0..1:
// worker/photon_time.py pass_time, the same on every worker), and its photons live at it: they
// leave the lights in their state then (lights/light_emit.cl) and are traced through the BVH at
// it (moving shapes where they are then, a moving triangle's normals then). Built without
// -DSCENE_MOTION the time reaches only the BVH, whose still records ignore it.
#include "scene/scene_data.cl"
#include "lights/light_emit.cl"
#include "sampling/sobol_owen.cl"

__kernel void photon_trace(
    GEOMETRY_PARAMS,
    SCENE_DATA_PARAMS,
    float4 scene_sphere,            // bounding sphere: centre, radius (environment photons)
    uint seed, uint pass, float time, int photon0, int n_photons, float power_scale,
    int max_depth, int rr_depth, int store_direct,
    __global float4* restrict out_pos,      // [i * max_depth + k]: position, surface normal (octahedral bits)
    __global float4* restrict out_dir,      // direction the photon came from (unit), 0
    __global float4* restrict out_power,    // power rgb, 0
    __global int* restrict out_count)
{
    int i = get_global_id(0);
    if (i >= n_photons) return;
    const SceneGeometry geo = scene_geometry(GEOMETRY_PARAMS_ARGS);
    SceneData sd = scene_data(SCENE_DATA_PARAMS_ARGS);
    uint photon = (uint)(photon0 + i);
    // The photon number is the sample index: emission is a low-discrepancy sequence over photons.
    Sampler smp = sampler_start(seed, pass, photon, 0u);

    float4 u0 = sampler_next_4x1d(&smp);
    float2 u_pos = sampler_next_2d(&smp);
    float2 u_dir = sampler_next_2d(&smp);
    EmittedPhoton ph;
    int stored = 0;
    if (light_emit(&sd, u0.x, u_pos, u_dir, time, scene_sphere.xyz, scene_sphere.w, &ph)) {
        float3 power = ph.power * power_scale;
        float3 beta = (float3)(1.0f);
        Ray ray;
        ray.o = ph.o;
        ray.d = ph.d;
        ray.tmax = RAY_TMAX_F;
        for (int depth = 0; depth < max_depth; ++depth) {
            smp.dim = 5u + 5u * (uint)depth;
            Hit hit;
            if (!scene_intersect_at(&geo, &ray, time, &hit)) break;
            Surface s = surface_at(&sd, &ray, &hit);
#ifdef SCENE_MOTION
            surface_at_time(&sd, &s, hit.prim, time);  // a moving triangle's normals at the pass's time
#endif
            float3 wo = -ray.d;
            Material m = material_load(sd.materials, s.material);
            material_apply_texture(&sd, &m, &s, 0.0f, ray.d);   // photons: the finest level
            int front = dot(s.ng, wo) > 0.0f;
            // a one-sided material's back face absorbs (every two-sided-by-nature type has the flag)
            if (!front && !(m.flags & MAT_FLAG_TWO_SIDED)) break;
            if (!material_is_delta(&m) && (depth > 0 || store_direct)) {
                int slot = i * max_depth + stored;
                // The normal of the side the photon arrived on: the gather matches it.
                out_pos[slot] = (float4)(s.p, as_float(encode_unit_vector(front ? s.ng : -s.ng)));
                out_dir[slot] = (float4)(wo, 0.0f);
                out_power[slot] = (float4)(power * beta, 0.0f);
                ++stored;
            }
            float3 ng = front ? s.ng : -s.ng;
            float3 ns = front ? s.ns : -s.ns;
            float eta_rel = 1.0f;
            if (m.type == MAT_DIELECTRIC) eta_rel = front ? m.p0 : 1.0f / m.p0;
            if (dot(ns, wo) <= 0.0f) ns = ng;
            float3 tt, tb;
            onb_from_normal(ns, &tt, &tb);
            float4 u1d = sampler_next_4x1d(&smp);
            float2 u_bsdf = sampler_next_2d(&smp);
            BsdfSample bs;
            if (!bsdf_sample(&m, to_local(wo, tt, tb, ns), u1d.y, u_bsdf, eta_rel, &bs)) break;
            float3 wi = to_world(bs.wi, tt, tb, ns);
            int refracted = bs.wi.z < 0.0f;
            if ((dot(wi, ng) > 0.0f) == refracted) break;
            beta *= bs.weight * (bs.eta * bs.eta);   // undo the radiance scaling of refraction
            if (depth + 1 >= rr_depth) {
                float q = fmin(max3(beta), 0.95f);
                if (u1d.z >= q) break;
                beta /= q;
            }
            if (!(max3(beta) > 0.0f)) break;
            ray.o = offset_origin(s.p, ng, wi);
            ray.d = wi;
            ray.tmax = RAY_TMAX_F;
        }
    }
    out_count[i] = stored;
}
