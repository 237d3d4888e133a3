// The gather pass of photon mapping: where a photon-mapped pixel's value is computed.
//
// Motion blur (an open camera.shutter): the gather of a pass is at that pass's time (`time`,
// the one its photons were traced at: worker/photon_time.py): the camera ray, every ray and
// shadow ray through the BVH, next-event estimation's lights and a moving triangle's normals
// are those of that time, so a pass is a still at its time and the passes' average the blur.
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
// photons of a cell are contiguous, and an open-addressing table maps a cell's packed
// coordinates to its range. The query visits the (2 reach + 1)^3 cells that can hold a
// photon within r_max, slab by slab, row by row, nearest side first, and stops a slab,
// row or cell list at its first entry beyond the current search radius. A cell's photons
// are tested 8 at a time (distance and normal, on vectors over the position planes); the
// ones that pass are kept with branch-free stores under a histogram of their squared
// distances, and the search radius is the far edge of the bin holding the k-th nearest;
// at the end that bin alone is ranked. Skipping is exact: the photons summed are the k
// nearest within r_max of a brute-force search (docs/photon-mapping.md).
// PHOTON_GATHER_NO_ESTIMATE (bench/photon.py --breakdown only) leaves the estimate out:
// what the camera path and direct light of a gather sample cost.
#include "scene/scene_data.cl"
#include "lights/light.cl"
#include "camera/camera.cl"
#include "camera/camera_motion.cl"
#include "sampling/sobol_owen.cl"

#define PHOTON_MAX_NEAREST 64
#define PHOTON_MAX_REACH 8   // cells visited on each side of the query's (MAX_REACH in worker/photon_map.py)
// PHOTON_GATHER_GENERIC_SUM (tests/test_photon_search.py): diffuse surfaces take the sum
// every other material takes (f_r from bsdf_eval per photon), so that a test reaches it.
#ifdef PHOTON_GATHER_GENERIC_SUM
#define PHOTON_DIFFUSE_SUM 0
#else
#define PHOTON_DIFFUSE_SUM 1
#endif

// The table slot a cell probes first (cell_hash on the host). photon_estimate forms it
// from per-axis terms, the same products and xors (the slot of a cell outside the key's
// range does not matter: its key matches no slot).
inline uint photon_cell_hash(int x, int y, int z, uint mask) {
    return (((uint)x * 73856093u) ^ ((uint)y * 19349663u) ^ ((uint)z * 83492791u)) & mask;
}

// A cell's key in the table: its coordinates packed x | y << 21 | z << 42 (cell_key on the
// host), formed per axis. A coordinate outside [0, 2^21) belongs to no cell: its term is
// PHOTON_NO_CELL (bit 63, which no stored key has), so the lookup finds nothing.
#define PHOTON_KEY_BITS 21
#define PHOTON_NO_CELL 0x8000000000000000UL
#define PHOTON_EMPTY_SLOT 0xFFFFFFFFFFFFFFFFUL   // an unused slot (EMPTY in both key words)
inline ulong photon_key_term(int c, int axis) {
    return (c >= 0 && c < (1 << PHOTON_KEY_BITS)) ? (ulong)c << (PHOTON_KEY_BITS * axis) : PHOTON_NO_CELL;
}

// The photon range [start, end) of the cell of key `key`, whose first slot is h (empty when
// the cell holds no photon). A slot is (key low word, key high word, start, end): one load.
inline int2 photon_cell_range(__global const int4* table, uint mask, ulong key, uint h) {
    for (;;) {   // the table is at most half full: an empty slot ends every probe sequence
        int4 e = table[h];
        ulong k = as_ulong(e.xy);
        if (k == key) return e.zw;
        if (k == PHOTON_EMPTY_SLOT) return (int2)(0, 0);
        h = (h + 1u) & mask;
    }
}

// Photons tested at once: the distance and normal tests of a cell's photons run on
// vectors of PHOTON_LANES (one AVX2 register of floats), over the position planes.
#define PHOTON_LANES 8
#define PHOTON_LANE_VEC float8
#define PHOTON_LANE_IVEC int8
#define PHOTON_LANE_UVEC uint8
// Element by element, which the compiler makes one unaligned load: PoCL's vload8 and
// any() are calls, not inlined (perf: 8 % of the gather).
#define PHOTON_VLOAD(p) ((PHOTON_LANE_VEC)((p)[0], (p)[1], (p)[2], (p)[3], (p)[4], (p)[5], (p)[6], (p)[7]))
#define PHOTON_VLOAD_U(p) ((PHOTON_LANE_UVEC)((p)[0], (p)[1], (p)[2], (p)[3], (p)[4], (p)[5], (p)[6], (p)[7]))

inline int photon_lane_bits(PHOTON_LANE_IVEC ok) {
    PHOTON_LANE_IVEC b = ok & (PHOTON_LANE_IVEC)(1, 2, 4, 8, 16, 32, 64, 128);
    int4 h = b.lo | b.hi;
    int2 q = h.lo | h.hi;
    return q.x | q.y;
}

// Lanes (as -1) whose photon normal (octahedral bits e) is within acos(0.9) of ng:
// dot(normalize(v), ng) >= 0.9 for the decoded v, without the square root and division.
inline PHOTON_LANE_IVEC photon_normals_match(PHOTON_LANE_UVEC e, float3 ng) {
    PHOTON_LANE_VEC qx = convert_float8(e & 0xFFFFu) * (2.0f / 65535.0f) - 1.0f;
    PHOTON_LANE_VEC qy = convert_float8(e >> 16) * (2.0f / 65535.0f) - 1.0f;
    PHOTON_LANE_VEC vz = 1.0f - fabs(qx) - fabs(qy);
    // (vector ?: rather than select() and isgreaterequal(), which PoCL leaves as calls)
    PHOTON_LANE_VEC t = vz < 0.0f ? -vz : (PHOTON_LANE_VEC)(0.0f);   // max(-vz, 0)
    PHOTON_LANE_VEC vx = qx + (qx >= 0.0f ? -t : t);
    PHOTON_LANE_VEC vy = qy + (qy >= 0.0f ? -t : t);
    PHOTON_LANE_VEC c = vx * ng.x + vy * ng.y + vz * ng.z;
    return (c > 0.0f) & (c * c >= 0.81f * (vx * vx + vy * vy + vz * vz));
}

// A kept photon (candidate or heap entry): its squared distance (non-negative floats order as their
// bits) above its index, so that one 64-bit compare orders them and one move carries both.
inline ulong photon_key(float d2, int id) { return ((ulong)as_uint(d2) << 32) | (uint)id; }
inline float photon_key_d2(ulong key) { return as_float((uint)(key >> 32)); }

// Put key at i and restore the max-heap property of the n below it (the root is the
// farthest kept). keys[n] is 0 (a sentinel below every entry), so the larger child is
// picked without a branch on l + 1 < n.
inline void photon_heap_sift_down(ulong* keys, int n, int i, ulong key) {
    for (;;) {
        int l = 2 * i + 1;
        if (l >= n) break;
        int c = l + (keys[l + 1] > keys[l]);
        if (keys[c] <= key) break;
        keys[i] = keys[c];
        i = c;
    }
    keys[i] = key;
}

// The kept photons (candidates): every photon that passed the tests while its distance
// bin was at most the k-th's, until the k-th's bin is known; then that bin alone is
// ranked. A histogram of squared distances over [0, r_max^2) in PHOTON_BINS equal bins
// (equal areas on a surface: about equally full) tells which bin holds the k-th nearest
// once k are kept, and the search radius is that bin's far edge: no heap is kept, a photon
// is taken with a few branch-free stores. A bin too crowded to fit (photons at one
// distance) hands the k nearest to the heap (photon_heap_of_nearest), which finishes the
// query as before.
#define PHOTON_BINS 64
#define PHOTON_CANDIDATES 128

// The histogram bin of squared distance d2 (scale = PHOTON_BINS / r_max^2): the vector and
// the scalar forms are the same float operations, so a photon's bin is always the same.
inline int photon_bin(float d2, float scale) {
    float b = d2 * scale;
    return (int)(b < (float)(PHOTON_BINS - 1) ? b : (float)(PHOTON_BINS - 1));
}
inline PHOTON_LANE_IVEC photon_lane_bin(PHOTON_LANE_VEC d2, float scale) {
    PHOTON_LANE_VEC b = d2 * scale;   // (a NaN or beyond r_max lane lands in the last bin)
    return convert_int8(b < (float)(PHOTON_BINS - 1) ? b : (PHOTON_LANE_VEC)(PHOTON_BINS - 1));
}

// The search radius^2 while the k-th nearest is in bin kbin: beyond the bin's far edge,
// with a margin for rounding (a photon culled by it is surely in a later bin).
inline float photon_bin_bound(int kbin, float scale, float r2max) {
    float b = (float)(kbin + 1) * 1.0001f / scale;
    return b < r2max ? b : r2max;
}

// cand[0, k) becomes a max-heap of the k nearest of cand[0, m) (m >= k), with the sentinel
// 0 at cand[k].
inline void photon_heap_of_nearest(ulong* cand, int m, int k) {
    ulong next = cand[k];
    cand[k] = 0;
    for (int h = k / 2 - 1; h >= 0; --h) photon_heap_sift_down(cand, k, h, cand[h]);
    for (int q = k; q < m; ++q) {
        ulong key = q == k ? next : cand[q];
        if (key < cand[0]) photon_heap_sift_down(cand, k, 0, key);
    }
}

// Photon estimate of reflected radiance at p toward wo_l (local frame tt, tb, ns).
// pos: the position planes x, y, z and the normal bits, `stride` floats apart (each
// padded with PHOTON_LANES entries past the last photon, so a vector load at any photon
// stays in the buffer).
inline float3 photon_estimate(const Material* m, float3 p, float3 wo_l, float3 tt, float3 tb, float3 ns, float3 ng,
                              __global const float* pos, int stride, __global const float4* dir_power,
                              __global const int4* table, int reach, uint mask, float4 grid, float r_max,
                              int k_max) {
    float3 g = (p - grid.xyz) * grid.w;
    float3 cf = floor(g);
    int3 c0 = convert_int3(cf);
    float3 f = g - cf;                                  // position in the cell, [0, 1]
    float edge = 1.0f / grid.w, edge2 = edge * edge;
    float r2max = r_max * r_max;
    float scale = (float)PHOTON_BINS / r2max;
    ulong cand[PHOTON_CANDIDATES + 1];   // + the sentinel of photon_heap_sift_down (heap mode)
    int hist[PHOTON_BINS];
    for (int b = 0; b < PHOTON_BINS; ++b) hist[b] = 0;
    float lane_d2[PHOTON_LANES] __attribute__((aligned(32)));
    int lane_b[PHOTON_LANES] __attribute__((aligned(32)));
    int n = 0;                       // candidates kept (heap mode: the heap's size)
    int kbin = PHOTON_BINS - 1;      // the k-th nearest's bin once k are kept (cum >= k)
    int cum = 0;                     // candidates in bins up to kbin
    int heap = 0;                    // cand[0, k) is a max-heap of the k nearest
    float bound = r2max;             // search radius^2
    __global const float* px = pos;
    __global const float* py = pos + stride;
    __global const float* pz = pos + 2 * stride;
    __global const uint* pn = (__global const uint*)(pos + 3 * stride);
    const PHOTON_LANE_IVEC lane = (PHOTON_LANE_IVEC)(0, 1, 2, 3, 4, 5, 6, 7);
    // Per axis, the cells at offsets 0, 1 and -1, 2 and -2, ... from p's, the side nearer p
    // first (the squared distance from p to their slab grows along the list), and what a cell
    // visit needs: that distance (world units), the cell key's and the hash's terms. The
    // query visits the cells z-slab by slab, row by row, cell by cell, each list in its order,
    // and stops a list at its first entry beyond the search radius (all later ones are too).
    float3 gap2[2 * PHOTON_MAX_REACH + 1];
    ulong3 key[2 * PHOTON_MAX_REACH + 1];
    uint3 hash[2 * PHOTON_MAX_REACH + 1];
    int nu = 2 * reach + 1;
    int3 near = f >= 0.5f ? (int3)(1) : (int3)(-1);   // per axis, the neighbour on p's side
    for (int u = 0; u < nu; ++u) {
        // u = 0, 1, 2, 3, 4: offsets 0, near, far, 2 near, 2 far (the slab distance grows with u)
        int3 d = (int3)((u + 1) / 2) * ((u & 1) ? near : -near);
        float3 df = convert_float3(d);
        float3 gap = df > 0.0f ? df - f : (df < 0.0f ? f - df - 1.0f : (float3)(0.0f));   // in cell edges
        gap2[u] = gap * gap * edge2;
        int3 c = c0 + d;
        key[u] = (ulong3)(photon_key_term(c.x, 0), photon_key_term(c.y, 1), photon_key_term(c.z, 2));
        hash[u] = as_uint3(c) * (uint3)(73856093u, 19349663u, 83492791u);
    }
    for (int iz = 0; iz < nu; ++iz) {
        float gz = gap2[iz].z;
        if (gz >= bound) break;   // this slab of cells and all later ones are beyond the radius
        for (int iy = 0; iy < nu; ++iy) {
            float gzy = gz + gap2[iy].y;
            if (gzy >= bound) break;   // this row and the later ones
            for (int ix = 0; ix < nu; ++ix) {
                if (gzy + gap2[ix].x >= bound) break;   // the cell's box, and the later ones', are beyond the radius
                uint h = (hash[ix].x ^ hash[iy].y ^ hash[iz].z) & mask;
                int2 range = photon_cell_range(table, mask, key[ix].x | key[iy].y | key[iz].z, h);
                for (int j0 = range.x; j0 < range.y; j0 += PHOTON_LANES) {
                    PHOTON_LANE_VEC dx = PHOTON_VLOAD(px + j0) - p.x;
                    PHOTON_LANE_VEC dy = PHOTON_VLOAD(py + j0) - p.y;
                    PHOTON_LANE_VEC dz = PHOTON_VLOAD(pz + j0) - p.z;
                    PHOTON_LANE_VEC d2 = dx * dx + dy * dy + dz * dz;
                    PHOTON_LANE_IVEC ok = (d2 < bound) & (lane < range.y - j0);
                    if (photon_lane_bits(ok) == 0) continue;
                    // Only photons on a surface like this one count: not those of a wall meeting
                    // it at a corner (colour would bleed), nor of the other side of a thin wall.
                    ok &= photon_normals_match(PHOTON_VLOAD_U(pn + j0), ng);
                    *(PHOTON_LANE_VEC*)lane_d2 = d2;
                    if (!heap) {
                        PHOTON_LANE_IVEC bin = photon_lane_bin(d2, scale);
                        int bits = photon_lane_bits(ok & (bin <= kbin));
                        if (bits == 0) continue;
                        if (n > PHOTON_CANDIDATES - PHOTON_LANES) {
                            // Full: drop the candidates of bins beyond the k-th's.
                            int w = 0;
                            for (int q = 0; q < n; ++q) {
                                ulong c = cand[q];
                                cand[w] = c;
                                w += photon_bin(photon_key_d2(c), scale) <= kbin;
                            }
                            n = w;
                            if (n > PHOTON_CANDIDATES - PHOTON_LANES) {   // one crowded bin: the heap takes over
                                photon_heap_of_nearest(cand, n, k_max);
                                n = k_max;
                                heap = 1;
                                bound = photon_key_d2(cand[0]);
                            }
                        }
                        if (!heap) {
                            *(PHOTON_LANE_IVEC*)lane_b = bin;
        #pragma unroll
                            for (int i = 0; i < PHOTON_LANES; ++i) {   // every lane stored, the kept ones counted
                                int a = (bits >> i) & 1;
                                cand[n] = photon_key(lane_d2[i], j0 + i);
                                n += a;
                                hist[lane_b[i]] += a;
                            }
                            cum += __builtin_popcount(bits);
                            if (cum - hist[kbin] >= k_max) {
                                // The bins below kbin hold k: find the k-th's bin again from the first.
                                int below = 0, b = 0;
                                while (below + hist[b] < k_max) below += hist[b++];
                                kbin = b;
                                cum = below + hist[b];
                                bound = photon_bin_bound(kbin, scale, r2max);
                            }
                            continue;
                        }
                    }
                    int bits = photon_lane_bits(ok);
                    while (bits) {   // heap mode: the photons in the lanes set, in order
                        int i = __builtin_ctz(bits);
                        bits &= bits - 1;
                        float d2i = lane_d2[i];
                        if (d2i >= bound) continue;   // the radius fell since the vector test
                        photon_heap_sift_down(cand, k_max, 0, photon_key(d2i, j0 + i));   // replaces the farthest
                        bound = photon_key_d2(cand[0]);
                    }
                }
            }
        }
    }
    if (n == 0) return (float3)(0.0f);
    // With k photons the radius is set by the k-th, which lies on the boundary: sum/(pi r^2)
    // would overestimate by k/(k-1) (the k-NN density bias), so that photon is left out of
    // the sum. Fewer than k photons: all of them, and the radius is r_max.
    float r2 = r2max;
    int first = 0;   // the photons summed: cand[first, n)
    if (heap) {
        first = k_max > 1;   // the root is the k-th
        r2 = k_max > 1 ? photon_key_d2(cand[0]) : r2max;
    } else if (cum >= k_max) {
        // The k-th nearest is the (k - below)-th of bin kbin: the candidates of earlier bins
        // come first, those of bin kbin are ranked (keys are distinct: they hold the index).
        ulong tied[PHOTON_CANDIDATES];
        int w = 0, t = 0;
        for (int q = 0; q < n; ++q) {
            ulong c = cand[q];
            int b = photon_bin(photon_key_d2(c), scale);
            cand[w] = c;
            w += b < kbin;
            tied[t] = c;
            t += b == kbin;
        }
        int rank_k = k_max - 1 - w;
        ulong kth = 0;
        for (int a = 0; a < t; ++a) {
            ulong c = tied[a];
            int rank = 0;
            for (int q = 0; q < t; ++q) rank += tied[q] < c;
            cand[w] = c;
            w += rank < rank_k;
            kth = rank == rank_k ? c : kth;
        }
        if (k_max > 1) {
            r2 = photon_key_d2(kth);
        } else {
            cand[w++] = kth;
        }
        n = w;
    }
    float3 sum = (float3)(0.0f);
    if (PHOTON_DIFFUSE_SUM && m->type == MAT_DIFFUSE) {
        // f_r is the constant albedo / pi (wherever wo and wi are above the surface): the
        // sum of the powers arriving from above, times f_r once.
        for (int q = first; q < n; ++q) {
            int j = (int)(uint)cand[q];
            if (dot(dir_power[2 * j].xyz, ns) > 1e-4f) sum += dir_power[2 * j + 1].xyz;
        }
        sum *= wo_l.z > 0.0f ? m->c0 * INV_PI_F : (float3)(0.0f);
    } else {
        for (int q = first; q < n; ++q) {
            int j = (int)(uint)cand[q];
            float3 wi_l = to_local(dir_power[2 * j].xyz, tt, tb, ns);
            if (wi_l.z <= 1e-4f) continue;
            sum += bsdf_eval(m, wo_l, wi_l) / wi_l.z * dir_power[2 * j + 1].xyz;   // f_r (eval includes cos)
        }
    }
    return sum * (1.0f / (PI_F * r2));
}

__kernel void photon_gather(
    GEOMETRY_PARAMS,
    SCENE_DATA_PARAMS,
    CAMERA_TILE_PARAMS,
    uint seed, float time, int max_depth, int use_nee,
    __global const float* restrict ph_pos, int ph_stride,
    __global const float4* restrict ph_dir_power,
    __global const int4* restrict ph_table,
    int ph_reach, uint ph_mask, float4 ph_grid, float r_max, int k_max,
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
    // the pass's time over the shutter: the camera then (its photons were traced at the same time)
    const CameraMotion cam_motion = CAMERA_MOTION_OF_PARAMS();
    if (cam_motion.keys > 0) ray.d = camera_primary_at(&cam, &cam_motion, film, time, &smp, &ray.o);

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
        if (!scene_intersect_at(&geo, &ray, time, &hit)) {
            L += beta * environment_radiance(&sd);
            break;
        }
        Surface s = surface_at(&sd, &ray, &hit);
#ifdef SCENE_MOTION
        surface_at_time(&sd, &s, hit.prim, time);  // a moving triangle's normals at the pass's time
#endif
        float3 wo = -ray.d;
        if (depth == 0) {
            coverage = 1.0f;
            aov0 = (float4)(hit.t * dot(ray.d, cam.forward) + cam.near_clip, s.ns);  // the ray starts on the near plane
        }
        L += beta * surface_emission(&sd, &s, wo);
        Material m = material_load(sd.materials, s.material);
        cone += hit.t;
        material_apply_texture(&sd, &m, &s, cam.type == CAMERA_ORTHOGRAPHIC ? cone_angle : cone_angle * cone, ray.d);  // parallel rays: a constant width
        if (depth == 0) aov1 = (float4)(material_albedo(&m), 1.0f);
        int front = dot(s.ng, wo) > 0.0f;
        float3 ng = front ? s.ng : -s.ng;
        float3 ns = front ? s.ns : -s.ns;
        float eta_rel = 1.0f;
        if (m.type == MAT_DIELECTRIC) eta_rel = front ? m.p0 : 1.0f / m.p0;
        else if (!front && !(m.flags & MAT_FLAG_TWO_SIDED)) break;  // a one-sided back face (a mirror's too) is black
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
            if (use_nee && nee_sample(&sd, &m, s.p, ng, tt, tb, ns, wo_l, 0, time, u1d.x, sampler_next_2d(&smp), &ls, &wi_l, &f,
                                      &shadow.o, &shadow.d, &shadow.tmax) &&
                !scene_occluded_at(&geo, &shadow, time))
                L += beta * f * ls.Le / ls.pdf;
#ifndef PHOTON_GATHER_NO_ESTIMATE
            L += beta * photon_estimate(&m, s.p, wo_l, tt, tb, ns, ng, ph_pos, ph_stride, ph_dir_power, ph_table,
                                        ph_reach, ph_mask, ph_grid, r_max, k_max);
#endif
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
