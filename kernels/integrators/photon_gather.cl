// The gather pass of photon mapping: where a photon-mapped pixel's value is computed.
//
// A camera path follows specular bounces (mirror, conductor, glass) to the first
// non-specular surface, adding emission it sees. There:
//   direct light   one next-event estimation sample (light sampling only), unless
//                  use_nee is 0: then the photon map holds direct light too,
//   indirect light the photon radiance estimate (Jensen 2001, Realistic Image
//                  Synthesis Using Photon Mapping, §7.1),
//                  L = sum_p f_r(x, w_p, w_o) dPhi_p / (pi r^2),
//                  over the n nearest photons within the maximum radius r_max
//                  (r = distance of the n-th nearest, which is then left out of the
//                  sum to remove the k-NN bias; or r_max when fewer are found).
// Photons live in a hashed uniform grid of cell size 2 r_max (worker/photon_map.py):
// the sphere of radius r_max around x overlaps at most the 2x2x2 block of cells
// nearest to it.
#include "scene/scene_data.cl"
#include "lights/light.cl"
#include "camera/camera.cl"
#include "sampling/sobol_owen.cl"

#define PHOTON_MAX_NEAREST 64

inline uint photon_cell_hash(int x, int y, int z, uint mask) {
    return (((uint)x * 73856093u) ^ ((uint)y * 19349663u) ^ ((uint)z * 83492791u)) & mask;
}

// Photon estimate of reflected radiance at s toward wo (both in world space).
inline float3 photon_estimate(const Material* m, float3 p, float3 wo_l, float3 tt, float3 tb, float3 ns, float3 ng,
                              __global const float4* pos, __global const float4* dir, __global const float4* pow_,
                              __global const int2* cells, uint mask, float4 grid, float r_max, int k_max) {
    float inv_cell = grid.w;
    float3 g = (p - grid.xyz) * inv_cell - 0.5f;
    int gx = (int)floor(g.x), gy = (int)floor(g.y), gz = (int)floor(g.z);
    float r2max = r_max * r_max;
    float d2s[PHOTON_MAX_NEAREST];
    int ids[PHOTON_MAX_NEAREST];
    int n = 0;
    float worst = 0.0f;   // largest d2 kept (when n == k_max)
    int worst_i = 0;
    for (int dz = 0; dz < 2; ++dz)
    for (int dy = 0; dy < 2; ++dy)
    for (int dx = 0; dx < 2; ++dx) {
        int2 range = cells[photon_cell_hash(gx + dx, gy + dy, gz + dz, mask)];
        for (int j = range.x; j < range.y; ++j) {
            float3 d = pos[j].xyz - p;
            float d2 = dot(d, d);
            if (d2 >= r2max) continue;
            // Only photons on a surface like this one count: not those of a wall meeting
            // it at a corner (colour would bleed), nor of the other side of a thin wall.
            if (dot(decode_unit_vector(as_uint(pos[j].w)), ng) < 0.9f) continue;
            if (n < k_max) {
                d2s[n] = d2; ids[n] = j;
                if (d2 > worst) { worst = d2; worst_i = n; }
                ++n;
            } else if (d2 < worst) {
                d2s[worst_i] = d2; ids[worst_i] = j;
                worst = 0.0f;
                for (int q = 0; q < n; ++q) if (d2s[q] > worst) { worst = d2s[q]; worst_i = q; }
            }
        }
    }
    if (n == 0) return (float3)(0.0f);
    // With n = k photons the radius is set by the k-th, which lies on the boundary:
    // sum/(pi r^2) would overestimate by k/(k-1) (the k-NN density bias), so that
    // photon is left out of the sum. Fewer than k photons: the radius is r_max.
    int full = (n == k_max && k_max > 1);
    float r2 = full ? worst : r2max;
    float3 sum = (float3)(0.0f);
    for (int q = 0; q < n; ++q) {
        if (full && q == worst_i) continue;
        int j = ids[q];
        float3 wi_l = to_local(dir[j].xyz, tt, tb, ns);
        if (wi_l.z <= 1e-4f) continue;
        sum += bsdf_eval(m, wo_l, wi_l) / wi_l.z * pow_[j].xyz;   // f_r (eval includes cos)
    }
    return sum * (1.0f / (PI_F * r2));
}

__kernel void photon_gather(
    GEOMETRY_PARAMS,
    SCENE_DATA_PARAMS,
    CAMERA_TILE_PARAMS,
    uint seed, int max_depth, int use_nee,
    __global const float4* restrict ph_pos,
    __global const float4* restrict ph_dir,
    __global const float4* restrict ph_power,
    __global const int2* restrict ph_cells,
    uint ph_mask, float4 ph_grid, float r_max, int k_max,
    SAMPLE_PARAMS)
{
    int gid = get_global_id(0);
    if (gid >= tile_w * tile_h * n_samples) return;
    const SceneGeometry geo = scene_geometry(GEOMETRY_PARAMS_ARGS);
    SceneData sd = scene_data(SCENE_DATA_PARAMS_ARGS);
    Camera cam = CAMERA_OF_PARAMS();
    Sampler smp;
    float2 film;
    Ray ray = camera_path_ray(&cam, gid, tile_x0, tile_y0, tile_w, tile_h, sample0, film_w, seed, 0u, 1, &smp, &film);

    float3 L = (float3)(0.0f), beta = (float3)(1.0f);
    float coverage = 0.0f;
    float4 aov0 = (float4)(0.0f), aov1 = (float4)(0.0f);
    // ray cone of the pixel (texture level of detail): spread angle, and the camera +
    // specular path length so far (the loop ends at the first rough surface)
    const float cone_angle = 2.0f * length(cam.up) / (float)film_h;
    float cone = 0.0f;
    for (int depth = 0; depth < max_depth; ++depth) {
        smp.dim = 2u + 4u * (uint)depth;
        Hit hit;
        if (!scene_intersect(&geo, &ray, &hit)) {
            L += beta * environment_radiance(&sd);
            break;
        }
        Surface s = surface_at(&sd, &ray, &hit);
        float3 wo = -ray.d;
        if (depth == 0) {
            coverage = 1.0f;
            aov0 = (float4)(hit.t * dot(ray.d, cam.forward), s.ns);
        }
        L += beta * surface_emission(&sd, &s, wo);
        Material m = material_load(sd.materials, s.material);
        cone += hit.t;
        material_apply_texture(&sd, &m, &s, cone_angle * cone, ray.d);
        if (depth == 0) aov1 = (float4)(material_albedo(&m), 1.0f);
        int front = dot(s.ng, wo) > 0.0f;
        float3 ng = front ? s.ng : -s.ng;
        float3 ns = front ? s.ns : -s.ns;
        float eta_rel = 1.0f;
        if (m.type == MAT_DIELECTRIC) eta_rel = front ? m.p0 : 1.0f / m.p0;
        else if (!front && !(m.flags & MAT_FLAG_TWO_SIDED) && !material_is_delta(&m)) break;
        if (dot(ns, wo) <= 0.0f) ns = ng;
        float3 tt, tb;
        onb_from_normal(ns, &tt, &tb);
        float3 wo_l = to_local(wo, tt, tb, ns);
        float4 u1d = sampler_next_4x1d(&smp);
        if (!material_is_delta(&m)) {
            // Direct light: light sampling alone (the photons carry no direct light).
            LightSample ls;
            float3 wi_l, f;
            Ray shadow;
            if (use_nee && nee_sample(&sd, &m, s.p, ng, tt, tb, ns, wo_l, 0, u1d.x, sampler_next_2d(&smp), &ls, &wi_l, &f,
                                      &shadow.o, &shadow.d, &shadow.tmax) &&
                !scene_occluded(&geo, &shadow))
                L += beta * f * ls.Le / ls.pdf;
            L += beta * photon_estimate(&m, s.p, wo_l, tt, tb, ns, ng, ph_pos, ph_dir, ph_power, ph_cells,
                                        ph_mask, ph_grid, r_max, k_max);
            break;
        }
        BsdfSample bs;
        if (!bsdf_sample(&m, wo_l, u1d.y, sampler_next_2d(&smp), eta_rel, &bs)) break;
        float3 wi = to_world(bs.wi, tt, tb, ns);
        int refracted = bs.wi.z < 0.0f;
        if ((dot(wi, ng) > 0.0f) == refracted) break;
        beta *= bs.weight;
        ray.o = offset_origin(s.p, ng, wi);
        ray.d = wi;
        ray.tmax = RAY_TMAX_F;
    }
    if (!all(isfinite(L))) L = (float3)(0.0f);
    out_radiance[gid] = (float4)(L, coverage);
    out_film[gid] = film;
    out_aov0[gid] = aov0;
    out_aov1[gid] = aov1;
}
