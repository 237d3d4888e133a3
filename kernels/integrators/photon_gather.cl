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
// Photons live in a grid of cells of edge r_max / split (worker/photon_map.py): the
// photons of a cell are contiguous, and an open-addressing table maps a cell's integer
// coordinates to its range. The query visits the (2 split + 1)^3 cells that can hold a
// photon within r_max, nearest first (the host's offsets table), and skips every cell
// whose box lies beyond the current search radius: r_max until k photons are kept, then
// the k-th nearest's distance. It keeps the k nearest in a max-heap, so a closer photon
// replaces the farthest in log k steps. Skipping is exact: the photons kept are the k
// nearest within r_max of a brute-force search (docs/photon-mapping.md).
#include "scene/scene_data.cl"
#include "lights/light.cl"
#include "camera/camera.cl"
#include "sampling/sobol_owen.cl"

#define PHOTON_MAX_NEAREST 64

inline uint photon_cell_hash(int x, int y, int z, uint mask) {
    return (((uint)x * 73856093u) ^ ((uint)y * 19349663u) ^ ((uint)z * 83492791u)) & mask;
}

// The photon range [start, end) of cell c (empty when the cell holds no photon).
inline int2 photon_cell_range(__global const int4* table, __global const int* starts, uint mask, int3 c) {
    uint h = photon_cell_hash(c.x, c.y, c.z, mask);
    for (;;) {   // the table is at most half full: an empty slot ends every probe sequence
        int4 e = table[h];
        if (e.w < 0) return (int2)(0, 0);
        if (e.x == c.x && e.y == c.y && e.z == c.z) return (int2)(starts[e.w], starts[e.w + 1]);
        h = (h + 1u) & mask;
    }
}

// Whether a photon's surface normal (octahedral bits) is within acos(0.9) of ng:
// dot(normalize(v), ng) >= 0.9 for the decoded v, without the square root and division.
inline int photon_normal_matches(uint e, float3 ng) {
    float2 q = (float2)((float)(e & 0xFFFFu), (float)(e >> 16)) * (2.0f / 65535.0f) - 1.0f;
    float3 v = (float3)(q.x, q.y, 1.0f - fabs(q.x) - fabs(q.y));
    float t = fmax(-v.z, 0.0f);
    v.x += v.x >= 0.0f ? -t : t;
    v.y += v.y >= 0.0f ? -t : t;
    float c = dot(v, ng);
    return c > 0.0f && c * c >= 0.81f * dot(v, v);
}

// Max-heap of (squared distance, photon) in d2s/ids: the root is the farthest kept.
inline void photon_heap_push(float* d2s, int* ids, int n, float d2, int id) {
    int i = n;
    while (i > 0) {
        int parent = (i - 1) >> 1;
        if (d2s[parent] >= d2) break;
        d2s[i] = d2s[parent]; ids[i] = ids[parent];
        i = parent;
    }
    d2s[i] = d2; ids[i] = id;
}

// Replace the root (the farthest) by a closer photon and restore the heap of n.
inline void photon_heap_replace_root(float* d2s, int* ids, int n, float d2, int id) {
    int i = 0;
    for (;;) {
        int l = 2 * i + 1;
        if (l >= n) break;
        int c = (l + 1 < n && d2s[l + 1] > d2s[l]) ? l + 1 : l;
        if (d2s[c] <= d2) break;
        d2s[i] = d2s[c]; ids[i] = ids[c];
        i = c;
    }
    d2s[i] = d2; ids[i] = id;
}

// Photon estimate of reflected radiance at s toward wo (both in world space).
inline float3 photon_estimate(const Material* m, float3 p, float3 wo_l, float3 tt, float3 tb, float3 ns, float3 ng,
                              __global const float4* pos, __global const float4* dir_power,
                              __global const int4* table, __global const int* starts, __global const char4* offsets,
                              int n_offsets, uint mask, float4 grid, float r_max, int k_max) {
    float3 g = (p - grid.xyz) * grid.w;
    float3 cf = floor(g);
    int3 c0 = convert_int3(cf);
    float3 f = g - cf;                                  // position in the cell, [0, 1]
    float edge = 1.0f / grid.w, edge2 = edge * edge;
    float r2max = r_max * r_max;
    float d2s[PHOTON_MAX_NEAREST];
    int ids[PHOTON_MAX_NEAREST];
    int n = 0;
    float bound = r2max;   // search radius^2: r_max, then the k-th nearest kept
    // Mirror the visiting order per axis so that of two cells equally far in the table the
    // one on p's side comes first: the k nearest fill sooner, the search radius falls sooner.
    int3 side = select((int3)(1), (int3)(-1), isgreaterequal(f, (float3)(0.5f)));
    for (int o = 0; o < n_offsets; ++o) {
        char4 off = offsets[o];
        off.xyz = convert_char3(convert_int3(off.xyz) * side);
        if ((float)off.w * edge2 >= bound) break;   // this cell and all later ones are too far
        float3 d = convert_float3(off.xyz);
        // distance from p to the cell's box, per axis, in cell edges
        float3 gap = select((float3)(0.0f), select(f - d - 1.0f, d - f, d > 0.0f), d != 0.0f);
        if (dot(gap, gap) * edge2 >= bound) continue;
        int2 range = photon_cell_range(table, starts, mask, c0 + convert_int3(off.xyz));
        for (int j = range.x; j < range.y; ++j) {
            float4 pj = pos[j];
            float3 dj = pj.xyz - p;
            float d2 = dot(dj, dj);
            if (d2 >= bound) continue;
            // Only photons on a surface like this one count: not those of a wall meeting
            // it at a corner (colour would bleed), nor of the other side of a thin wall.
            if (!photon_normal_matches(as_uint(pj.w), ng)) continue;
            if (n < k_max) {
                photon_heap_push(d2s, ids, n, d2, j);
                if (++n == k_max) bound = d2s[0];
            } else {
                photon_heap_replace_root(d2s, ids, n, d2, j);
                bound = d2s[0];
            }
        }
    }
    if (n == 0) return (float3)(0.0f);
    // With n = k photons the radius is set by the k-th, which lies on the boundary:
    // sum/(pi r^2) would overestimate by k/(k-1) (the k-NN density bias), so that
    // photon (the heap's root) is left out of the sum. Fewer than k photons: the radius is r_max.
    int full = (n == k_max && k_max > 1);
    float r2 = full ? d2s[0] : r2max;
    float3 sum = (float3)(0.0f);
    for (int q = full; q < n; ++q) {
        int j = ids[q];
        float3 wi_l = to_local(dir_power[2 * j].xyz, tt, tb, ns);
        if (wi_l.z <= 1e-4f) continue;
        sum += bsdf_eval(m, wo_l, wi_l) / wi_l.z * dir_power[2 * j + 1].xyz;   // f_r (eval includes cos)
    }
    return sum * (1.0f / (PI_F * r2));
}

__kernel void photon_gather(
    GEOMETRY_PARAMS,
    SCENE_DATA_PARAMS,
    CAMERA_TILE_PARAMS,
    uint seed, int max_depth, int use_nee,
    __global const float4* restrict ph_pos,
    __global const float4* restrict ph_dir_power,
    __global const int4* restrict ph_table,
    __global const int* restrict ph_starts,
    __global const char4* restrict ph_offsets,
    int ph_n_offsets, uint ph_mask, float4 ph_grid, float r_max, int k_max,
    SAMPLE_PARAMS)
{
    // Work-items run pixel-major (consecutive items: the samples of one pixel), so that a
    // work-group's queries land in the same few cells and find their photons in cache;
    // sample-major (the item order of the outputs) would sweep the whole tile's photons
    // between two visits of a cell. The outputs keep their layout: item = s * pixels + p.
    int wi = get_global_id(0);
    if (wi >= tile_w * tile_h * n_samples) return;
    int gid = (wi % n_samples) * (tile_w * tile_h) + wi / n_samples;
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
            L += beta * photon_estimate(&m, s.p, wo_l, tt, tb, ns, ng, ph_pos, ph_dir_power, ph_table,
                                        ph_starts, ph_offsets, ph_n_offsets, ph_mask, ph_grid, r_max, k_max);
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
