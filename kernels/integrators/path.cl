// Unidirectional path tracing: where a pixel sample's radiance is computed.
//
// One work-item per (pixel, sample) of a tile pass. For each path vertex:
//   1. emission hit by the previous BSDF sample, weighted by MIS against light sampling
//   2. next-event estimation: one light sample, shadow ray, MIS (power heuristic)
//   3. BSDF importance sampling of the continuation, Russian roulette
// max_depth counts segments (camera ray = 1), as Mitsuba's path integrator.
// Outputs per sample: radiance + coverage, film position, and first-hit AOVs;
// film/splat.cl filters them into the tile's pixel sums.
#include "integrators/scene_data.cl"
#include "lights/light.cl"
#include "camera/pinhole.cl"
#include "sampling/sobol_owen.cl"

inline float power_heuristic(float a, float b) {
    float a2 = a * a, b2 = b * b;
    return (a2 + b2) > 0.0f ? a2 / (a2 + b2) : 0.0f;
}

__kernel void path_trace(
    GEOMETRY_PARAMS,
    SCENE_DATA_PARAMS,
    float4 cam_origin, float4 cam_right, float4 cam_up, float4 cam_forward,
    int film_w, int film_h,
    int tile_x0, int tile_y0, int tile_w, int tile_h,
    int sample0, int n_samples,
    uint seed, uint sampler_kind, int max_depth, int rr_depth,
    __global float4* restrict out_radiance,   // rgb, coverage
    __global float2* restrict out_film,       // film position in pixels
    __global float4* restrict out_aov0,       // depth, normal xyz
    __global float4* restrict out_aov1)       // albedo rgb, 1
{
    int gid = get_global_id(0);
    int tile_pixels = tile_w * tile_h;
    if (gid >= tile_pixels * n_samples) return;
    GEOMETRY_INIT(geo);
    SCENE_DATA_INIT(sd);

    // Consecutive work-items take neighbouring pixels at the same sample index: coherent rays.
    int s_local = gid / tile_pixels;
    int p_local = gid - s_local * tile_pixels;
    int px = tile_x0 + p_local % tile_w;
    int py = tile_y0 + p_local / tile_w;
    uint sample_index = (uint)(sample0 + s_local);

    Sampler smp = sampler_start(seed, (uint)(py * film_w + px), sample_index, sampler_kind);
    float2 film = (float2)((float)px, (float)py) + sampler_next_2d(&smp);
    Camera cam = camera_make(cam_origin, cam_right, cam_up, cam_forward, film_w, film_h);
    Ray ray = camera_ray(&cam, film);

    float3 L = (float3)(0.0f);
    float3 beta = (float3)(1.0f);
    float coverage = 0.0f;
    float4 aov0 = (float4)(0.0f);
    float4 aov1 = (float4)(0.0f);
    float prev_pdf = 0.0f;      // solid-angle pdf of the BSDF sample that made this segment
    int prev_delta = 1;         // camera rays count as delta: emitters they see get weight 1
    float3 prev_p = ray.o;
    float eta_scale = 1.0f;     // removes radiance scaling by refraction from the RR estimate

    for (int depth = 0; depth < max_depth; ++depth) {
        Hit hit;
        if (!scene_intersect(&geo, &ray, &hit)) {
            float3 Le = environment_radiance(&sd);
            if (any(Le > 0.0f)) {
                float w = prev_delta ? 1.0f : power_heuristic(prev_pdf, environment_pdf(&sd));
                L += beta * Le * w;
            }
            break;
        }
        Surface s = surface_at(&sd, &ray, &hit);
        float3 wo = -ray.d;   // unit: camera and BSDF directions are normalised
        if (depth == 0) {
            coverage = 1.0f;
            aov0 = (float4)(hit.t * dot(ray.d, cam.forward) * rsqrt(dot(cam.forward, cam.forward)), s.ns);
        }

        // 1. Emission reached by the BSDF sample (or the camera ray).
        float3 Le = surface_emission(&sd, &s, wo);
        if (any(Le > 0.0f)) {
            float w = 1.0f;
            if (!prev_delta && s.light >= 0)
                w = power_heuristic(prev_pdf, light_pdf_at(&sd, s.light, prev_p, s.p, s.ng));
            L += beta * Le * w;
        }
        if (depth + 1 >= max_depth) break;

        // Orient the shading frame toward wo; one-sided materials are black from behind.
        Material m = material_load(sd.materials, s.material);
        if (depth == 0) aov1 = (float4)(material_albedo(&m), 1.0f);
        int front = dot(s.ng, wo) > 0.0f;
        float3 ng = front ? s.ng : -s.ng;
        float3 ns = front ? s.ns : -s.ns;
        float eta_rel = 1.0f;
        if (m.type == MAT_DIELECTRIC) eta_rel = front ? m.p0 : 1.0f / m.p0;
        else if (!front && !(m.flags & MAT_FLAG_TWO_SIDED) && (m.type == MAT_DIFFUSE || m.type == MAT_BLINN_PHONG)) break;
        if (dot(ns, wo) <= 0.0f) ns = ng;   // shading normal facing away: fall back to geometry
        float3 tt, tb;
        onb_from_normal(ns, &tt, &tb);
        float3 wo_l = to_local(wo, tt, tb, ns);

        // 2. Next-event estimation (not for delta BSDFs: they cannot meet a sampled direction).
        VertexSamples u = sampler_vertex(&smp, depth);
        if (!material_is_delta(&m) && sd.n_lights > 0) {
            LightSample ls;
            if (light_sample(&sd, s.p, u.choose_light, u.light, &ls) && ls.pdf > 0.0f) {
                float3 wi_l = to_local(ls.wi, tt, tb, ns);
                // Reject directions on the wrong side of the true surface (shading-normal leaks).
                if (wi_l.z > 0.0f && dot(ls.wi, ng) > 0.0f) {
                    float3 f = bsdf_eval(&m, wo_l, wi_l);
                    if (any(f > 0.0f)) {
                        Ray shadow;
                        shadow.o = offset_origin(s.p, ng, ls.wi);
                        if (ls.dist >= RAY_TMAX_F) {
                            shadow.d = ls.wi;
                            shadow.tmax = RAY_TMAX_F;
                        } else {
                            // Aim at the sampled point; stop short of it by more than the origin offset.
                            shadow.d = (s.p + ls.wi * ls.dist) - shadow.o;
                            shadow.tmax = 1.0f - 1.0e-4f;
                        }
                        if (!scene_occluded(&geo, &shadow)) {
                            float w = ls.delta ? 1.0f : power_heuristic(ls.pdf, bsdf_pdf(&m, wo_l, wi_l));
                            L += beta * f * ls.Le * (w / ls.pdf);
                        }
                    }
                }
            }
        }

        // 3. BSDF sampling of the next direction.
        BsdfSample bs;
        if (!bsdf_sample(&m, wo_l, u.choose_lobe, u.bsdf, eta_rel, &bs)) break;
        float3 wi = to_world(bs.wi, tt, tb, ns);
        // A reflection must leave on wo's side of the geometry, a refraction on the other.
        int refracted = bs.wi.z < 0.0f;
        if ((dot(wi, ng) > 0.0f) == refracted) break;
        beta *= bs.weight;
        eta_scale *= bs.eta * bs.eta;
        prev_pdf = bs.pdf;
        prev_delta = bs.delta;
        prev_p = s.p;

        // Russian roulette once the path has rr_depth segments (Mitsuba's rule).
        if (depth + 1 >= rr_depth) {
            float q = fmin(max3(beta) * eta_scale, 0.95f);
            if (u.roulette >= q) break;
            beta /= q;
        }
        if (!any(beta > 0.0f)) break;
        ray.o = offset_origin(s.p, ng, wi);
        ray.d = wi;
        ray.tmax = RAY_TMAX_F;
    }

    // A NaN or infinity would poison every pixel its filter reaches: drop the sample's radiance.
    if (!all(isfinite(L))) L = (float3)(0.0f);
    out_radiance[gid] = (float4)(L, coverage);
    out_film[gid] = film;
    out_aov0[gid] = aov0;
    out_aov1[gid] = aov1;
}
