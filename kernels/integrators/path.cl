// Unidirectional path tracing: where a pixel sample's radiance is computed.
//
// For each path vertex:
//   1. emission hit by the previous BSDF sample, weighted by MIS against light sampling
//   2. next-event estimation: one light sample, shadow ray, MIS (power heuristic)
//   3. BSDF importance sampling of the continuation, Russian roulette
// max_depth counts segments (camera ray = 1), as Mitsuba's path integrator.
// Outputs per sample: radiance + coverage, film position, and first-hit AOVs;
// film/splat.cl filters them into the tile's pixel sums.
//
// SIMD across samples: each work-item traces LANES paths at once, one per lane
// of float8 or float16 state vectors (LANES = 8 or 16 by the CPU:
// worker/integrators/path.py default_lanes), with the lane-generic
// sampler, camera, BSDF and light code (core/lanes.cl) and the packet ray
// queries of integrators/packet_trace.cl. PoCL vectorises across work-items
// only for loop-free kernels, so this is how the bounce loop uses the SIMD
// units. A work-item owns LANES x rounds consecutive samples of the pass; a lane
// whose path ends takes the next one not yet taken, so the lanes stay busy until
// the work-item's samples run out. The random numbers of a sample depend only
// on (seed, pixel, sample index, dimension), never on its lane or turn.
#ifndef LANES
#define LANES 8  // the host picks 8 or 16 (worker/integrators/path.py default_lanes)
#endif
#include "core/lanes.cl"
#include "scene/scene_data.cl"
#include "lights/light.cl"
#include "camera/camera.cl"
#include "camera/camera_motion.cl"
#include "sampling/sobol_owen.cl"
#include "integrators/packet_trace.cl"

// PATH_BSDF_ONLY (tests): BSDF sampling alone, no light sampling and no MIS: an
// estimator independent of the light-sampling code, that the full one must agree with.
#ifdef PATH_BSDF_ONLY
#define PATH_NEE 0
#else
#define PATH_NEE 1
#endif
// PATH_NEE_ONLY (tests): light sampling alone past the camera ray, no MIS: an emitter that a BSDF-sampled ray
// meets counts 0 and a light sample weight 1, the estimator of the light-sampling pdfs alone (as PATH_BSDF_ONLY
// is of the BSDF's: the two must agree).
#ifdef PATH_NEE_ONLY
#define PATH_MIS 0
#else
#define PATH_MIS 1
#endif

inline lf power_heuristic(lf a, lf b) {
    lf a2 = a * a, b2 = b * b;
    return (a2 + b2) > 0.0f ? a2 / (a2 + b2) : LF(0.0f);
}

#if LANES == 16
#define LANE_IDS ((li)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15))
#define LANE_BITS ((li)(1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024, 2048, 4096, 8192, 16384, 32768))
#elif LANES == 8
#define LANE_IDS ((li)(0, 1, 2, 3, 4, 5, 6, 7))
#define LANE_BITS ((li)(1, 2, 4, 8, 16, 32, 64, 128))
#endif

// Shadow rays wait in a queue until a full packet of them is ready: next-event
// estimation needs one in only some lanes (about 60 % on the Cornell box), and a
// packet query costs the same however few lanes are active. An entry holds the
// ray, the contribution its sample adds if the ray is unoccluded (the MIS-weighted
// f Le / pdf times the path throughput) and the sample it belongs to; an
// unoccluded entry adds its contribution to that sample's radiance in the output
// buffer, which the path's own part is added to when it ends (so the order of
// the two does not matter). The queue holds fewer than LANES entries between
// bounces; a bounce adds at most LANES.
// The sampler dimension of a sample's time over the shutter (far from the vertices' 2 + 5 depth).
#define PATH_TIME_DIM 0xFFFFu
#define SQ_VECS 2
typedef struct {
    lf ox[SQ_VECS], oy[SQ_VECS], oz[SQ_VECS], dx[SQ_VECS], dy[SQ_VECS], dz[SQ_VECS], tmax[SQ_VECS], tm[SQ_VECS];
    lf cr[SQ_VECS], cg[SQ_VECS], cb[SQ_VECS];
    li item[SQ_VECS];
    int n;
} ShadowQueue;

// Append the lanes of mask `bits` of v at dst[n...] (in lane order).
#if LANES == 16 && defined(__AVX512F__)
#define SQ_APPEND(dst, n, val, bits) \
    __builtin_ia32_compressstoresf512_mask((void*)(((float*)(dst)) + (n)), (val), (unsigned short)(bits))
#define SQ_APPEND_I(dst, n, val, bits) \
    __builtin_ia32_compressstoresi512_mask((void*)(((int*)(dst)) + (n)), (val), (unsigned short)(bits))
#elif LANES == 8 && defined(__AVX2__)
// AVX2 has no compress: the set lanes' indices are gathered once per push (sq_compress_index),
// then each row is one lane permute (vpermps) and one unaligned 8-float store at dst + n (the
// row holds SQ_VECS * 8 floats and n < 8, so the store stays inside it; lanes past the
// pushed ones are overwritten by later pushes or never read).
typedef struct __attribute__((packed, may_alias)) { float8 v; } SqRow8;
typedef struct __attribute__((packed, may_alias)) { int8 v; } SqRowI8;
inline int8 sq_compress_index(int bits) {
    uint packed = 0u;
    int k = 0;
    for (int b = bits; b; b &= b - 1, k += 4) packed |= (uint)__builtin_ctz(b) << k;
    return as_int8((uint8)(packed) >> (uint8)(0u, 4u, 8u, 12u, 16u, 20u, 24u, 28u)) & (int8)(7);
}
#define SQ_APPEND(dst, n, val, bits) \
    (((SqRow8*)(((float*)(dst)) + (n)))->v = __builtin_ia32_permvarsf256((val), sq_idx))
#define SQ_APPEND_I(dst, n, val, bits) \
    (((SqRowI8*)(((int*)(dst)) + (n)))->v = as_int8(__builtin_ia32_permvarsf256(as_float8(val), sq_idx)))
#define SQ_COMPRESS_INDEX(bits) const int8 sq_idx = sq_compress_index(bits)
#else
#define SQ_APPEND(dst, n, val, bits)                                               \
    {                                                                              \
        lf_lanes u_;                                                               \
        u_.v = (val);                                                                \
        int k_ = (n);                                                              \
        for (int b_ = (bits); b_; b_ &= b_ - 1) ((float*)(dst))[k_++] = u_.a[__builtin_ctz(b_)]; \
    }
#define SQ_APPEND_I(dst, n, val, bits)                                             \
    {                                                                              \
        li_lanes u_;                                                               \
        u_.v = (val);                                                                \
        int k_ = (n);                                                              \
        for (int b_ = (bits); b_; b_ &= b_ - 1) ((int*)(dst))[k_++] = u_.a[__builtin_ctz(b_)]; \
    }
#endif

#ifndef SQ_COMPRESS_INDEX
#define SQ_COMPRESS_INDEX(bits)
#endif
inline void shadow_push(ShadowQueue* q, int bits, lv3 o, lv3 d, lf tmax, lf time, lv3 c, li item) {
    SQ_COMPRESS_INDEX(bits);
    // (n read once: the rows' stores are may_alias, so q->n was loaded again after each of them)
    const int n = q->n;
    SQ_APPEND(q->tm, n, time, bits);
    SQ_APPEND(q->ox, n, o.x, bits);
    SQ_APPEND(q->oy, n, o.y, bits);
    SQ_APPEND(q->oz, n, o.z, bits);
    SQ_APPEND(q->dx, n, d.x, bits);
    SQ_APPEND(q->dy, n, d.y, bits);
    SQ_APPEND(q->dz, n, d.z, bits);
    SQ_APPEND(q->tmax, n, tmax, bits);
    SQ_APPEND(q->cr, n, c.x, bits);
    SQ_APPEND(q->cg, n, c.y, bits);
    SQ_APPEND(q->cb, n, c.z, bits);
    SQ_APPEND_I(q->item, n, item, bits);
    q->n = n + __builtin_popcount(bits);
}

// Trace the first min(n, LANES) entries and drop them from the queue.
inline void shadow_trace(ShadowQueue* q, const SceneGeometry* geo, int packet_mode, __global float4* restrict out) {
    const int m = q->n < LANES ? q->n : LANES;
    const li active = LANE_IDS < m;
    const li lit = active & !packet_occluded(geo, packet_mode, v3(q->ox[0], q->oy[0], q->oz[0]),
                                             v3(q->dx[0], q->dy[0], q->dz[0]), q->tmax[0], q->tm[0], active);
    const li keep = lit & v3_all_finite(v3(q->cr[0], q->cg[0], q->cb[0]));
    lf_lanes r, g, b;
    li_lanes it;
    r.v = q->cr[0]; g.v = q->cg[0]; b.v = q->cb[0]; it.v = q->item[0];
    for (int bits = lane_bits(keep); bits; bits &= bits - 1) {
        const int l = __builtin_ctz(bits);
        out[it.a[l]] += (float4)(r.a[l], g.a[l], b.a[l], 0.0f);
    }
    q->ox[0] = q->ox[1]; q->oy[0] = q->oy[1]; q->oz[0] = q->oz[1];
    q->dx[0] = q->dx[1]; q->dy[0] = q->dy[1]; q->dz[0] = q->dz[1];
    q->tmax[0] = q->tmax[1];
    q->tm[0] = q->tm[1];
    q->cr[0] = q->cr[1]; q->cg[0] = q->cg[1]; q->cb[0] = q->cb[1];
    q->item[0] = q->item[1];
    q->n -= m;
}

// Camera rays wait in a queue too: the next samples' primary rays, samplers and times
// are made LANES at a time (one vector of camera_path_start per LANES samples), and a
// lane whose path ends takes the next entry. Refilling one or two lanes at a bounce
// (the usual case) made a whole vector of camera rays for them. Entry k of the two
// halves is sample qbase + k; half 0 holds the samples from qbase, half 1 the LANES after.
// A sample's entry is what it computed before (camera_path_start of its own item): the
// same rays and random numbers, whichever lane takes it.
enum { CQ_OX, CQ_OY, CQ_OZ, CQ_DX, CQ_DY, CQ_DZ, CQ_TIME, CQ_PIXEL, CQ_KEY, CQ_SKEY, CQ_INDEX, CQ_RINDEX, CQ_FIELDS };
typedef struct {
    lf f[CQ_FIELDS][2];   // lu fields stored by their bits
    int qbase;
} CameraQueue;

// Half `h` of the queue: samples first .. first + LANES - 1 (those below `end`: the
// work-item's), and their film positions and zeroed radiance in the outputs.
inline void camera_queue_fill(CameraQueue* cq, int h, int first, int end, const Camera* cam, const CameraMotion* cam_motion,
                              int cam_moving, int tile_x0, int tile_y0, int tile_w, int tile_h, int sample0, int film_w,
                              uint seed, uint sampler_kind, __global float2* restrict out_film,
                              __global float4* restrict out_radiance) {
    const li items = LI(first) + LANE_IDS;
    Sampler s2;
    lv3 org, dir;
    const lv2 film = camera_path_start(cam, items < end ? items : LI(first), tile_x0, tile_y0, tile_w, tile_h, sample0,
                                       film_w, seed, sampler_kind, 1, &s2, &org, &dir);
    // motion blur: the time comes from the sample's own counter (an independent number of its key,
    // dimension PATH_TIME_DIM), so sample i of a pixel has it whatever the tile or pass
    const lf time = uint_to_unit_float(sampler_hash(&s2, LU(PATH_TIME_DIM), 13u));
    if (cam_moving) dir = camera_primary_at(cam, cam_motion, film, time, &s2, &org);  // the camera at that time
    cq->f[CQ_OX][h] = org.x; cq->f[CQ_OY][h] = org.y; cq->f[CQ_OZ][h] = org.z;
    cq->f[CQ_DX][h] = dir.x; cq->f[CQ_DY][h] = dir.y; cq->f[CQ_DZ][h] = dir.z;
    cq->f[CQ_TIME][h] = time;
    cq->f[CQ_PIXEL][h] = lu_as_lf(s2.pixel); cq->f[CQ_KEY][h] = lu_as_lf(s2.key);
    cq->f[CQ_SKEY][h] = lu_as_lf(s2.skey); cq->f[CQ_INDEX][h] = lu_as_lf(s2.index);
    cq->f[CQ_RINDEX][h] = lu_as_lf(s2.rindex);
    lf_lanes fx, fy;
    fx.v = film.x; fy.v = film.y;
    const int n = end - first < LANES ? end - first : LANES;   // (min() would be a library call)
    for (int l = 0; l < n; ++l) {
        out_film[first + l] = (float2)(fx.a[l], fy.a[l]);
        out_radiance[first + l] = (float4)(0.0f);   // shadow rays of the sample add to it
    }
}
#define CAMERA_QUEUE_FILL(cq, h, first)                                                                       \
    camera_queue_fill(&(cq), (h), (first), end, &cam, &cam_motion, cam_moving, tile_x0, tile_y0, tile_w, tile_h, \
                      sample0, film_w, seed, sampler_kind, out_film, out_radiance)

// Per-lane ranks (0 .. LANES - 1) of a refill's taking lanes: a nibble per lane in one
// uint on 8 lanes, lane stores and one vector load otherwise.
#if LANES == 8
#define LANE_RANKS_DECL uint ranks_ = 0u
#define LANE_RANK_SET(l, r) (ranks_ |= (uint)(r) << (4 * (l)))
#define LANE_RANKS() (as_int8((uint8)(ranks_) >> (uint8)(0u, 4u, 8u, 12u, 16u, 20u, 24u, 28u)) & (int8)(15))
#else
#define LANE_RANKS_DECL li_lanes ranks_; ranks_.v = LI(0)
#define LANE_RANK_SET(l, r) (ranks_.a[l] = (r))
#define LANE_RANKS() (ranks_.v)
#endif

// Field f of the entries e (0 .. 2 LANES - 1) per lane.
inline lf camera_queue_pick(const CameraQueue* cq, int f, li e) {
#if LANES == 8 && defined(__AVX2__)
    const int8 k = e & (int8)(7);
    const float8 a = __builtin_ia32_permvarsf256(cq->f[f][0], k), b = __builtin_ia32_permvarsf256(cq->f[f][1], k);
    return e < LANES ? a : b;
#else
    const float* row = (const float*)cq->f[f];
    li_lanes ev;
    lf_lanes r;
    ev.v = e;
    for (int l = 0; l < LANES; ++l) r.a[l] = row[ev.a[l] & (2 * LANES - 1)];
    return r.v;
#endif
}

__kernel void path_trace(
    GEOMETRY_PARAMS,
    SCENE_DATA_PARAMS,
    CAMERA_TILE_PARAMS,
    PATH_SETTINGS_PARAMS,
    SAMPLE_PARAMS)  // (kernels/layout/kernel_args.py)
{
    const int n_items = tile_w * tile_h * n_samples;
    const int base = get_global_id(0) * LANES * rounds;
    if (base >= n_items) return;
    const int end = min(n_items, base + LANES * rounds);
    const SceneGeometry geo = scene_geometry(GEOMETRY_PARAMS_ARGS);
    SceneData sd = scene_data(SCENE_DATA_PARAMS_ARGS);
    const Camera cam = CAMERA_OF_PARAMS();
    const CameraMotion cam_motion = CAMERA_MOTION_OF_PARAMS();
    const float depth_scale = 1.0f / __builtin_sqrtf(dot(cam.forward, cam.forward));
    const float3 env_Le = environment_radiance(&sd);
    const float env_pdf = environment_pdf(&sd);
    const Envmap env_img = environment_image(&sd);   // width 0: none (a constant environment, or none)
    const float env_pmf = environment_pmf(&sd);
    const int env_on = env_Le.x > 0.0f || env_Le.y > 0.0f || env_Le.z > 0.0f || env_img.width > 0;
    // The ray cone of a pixel (texture level of detail): its spread angle per unit length. An orthographic
    // camera's rays are parallel: its pixel is as wide (cam.up: half the film's height in world units) at any distance.
    const float cone_angle = 2.0f * __builtin_sqrtf(dot(cam.up, cam.up)) / (float)film_h;
    const int cone_parallel = cam.type == CAMERA_ORTHOGRAPHIC;

    // Per-lane path state.
    int next_item = base;     // the work-item's next sample not yet taken by a lane
    li item = LI(base);       // each lane's current sample
    li alive = LI(0);
    li depth = LI(0);
    lv3 o = v3_uni(cam.origin), d = v3_splat(LF(0.0f));
    lv3 L = v3_splat(LF(0.0f)), beta = v3_splat(LF(0.0f));
    lf coverage = LF(0.0f);
    lf prev_pdf = LF(0.0f);   // solid-angle pdf of the BSDF sample that made this segment
    li prev_delta = LI(0);    // camera rays count as delta: emitters they see get weight 1
    lv3 prev_p = o;
    lf eta_scale = LF(1.0f);  // removes radiance scaling by refraction from the RR estimate
    lf cone = LF(0.0f);       // length of the camera + specular segments so far; -1 past a rough bounce
    lf time = LF(0.0f);       // the sample's time over the shutter, [0, 1): every ray of the path is traced at it
    Sampler smp = sampler_start(seed, LU(0u), LU(0u), sampler_kind);
    ShadowQueue sq;
    sq.n = 0;
    CameraQueue cq;
    cq.qbase = base;
    CAMERA_QUEUE_FILL(cq, 0, base);
    if (base + LANES < end) CAMERA_QUEUE_FILL(cq, 1, base + LANES);

    for (;;) {
        // Lanes without a path take their next sample.
        const li idle = !alive;
        if (lany(idle) && next_item < end) {
            // idle lanes take the next samples in lane order
            // (ranks: each taking lane's rank among them, built in registers: lane stores
            // read back as a vector would wait for the stores to retire)
            const int first_item = next_item;
            const int pos = next_item - cq.qbase;   // < LANES: the first taker's queue entry
            int take = 0;
            LANE_RANKS_DECL;
            for (int bits = lane_bits(idle); bits && next_item < end; bits &= bits - 1) {
                const int l = __builtin_ctz(bits);
                LANE_RANK_SET(l, next_item - first_item);
                next_item++;
                take |= 1 << l;
            }
            const li start = (LANE_BITS & take) != 0;
            const li rank = LANE_RANKS();
            item = start ? LI(first_item) + rank : item;
            const li e = LI(pos) + rank;
            o = v3_sel(start, v3(camera_queue_pick(&cq, CQ_OX, e), camera_queue_pick(&cq, CQ_OY, e), camera_queue_pick(&cq, CQ_OZ, e)), o);
            d = v3_sel(start, v3(camera_queue_pick(&cq, CQ_DX, e), camera_queue_pick(&cq, CQ_DY, e), camera_queue_pick(&cq, CQ_DZ, e)), d);
            time = start ? camera_queue_pick(&cq, CQ_TIME, e) : time;
            smp.pixel = start ? lf_as_lu(camera_queue_pick(&cq, CQ_PIXEL, e)) : smp.pixel;
            smp.key = start ? lf_as_lu(camera_queue_pick(&cq, CQ_KEY, e)) : smp.key;
            smp.skey = start ? lf_as_lu(camera_queue_pick(&cq, CQ_SKEY, e)) : smp.skey;
            smp.index = start ? lf_as_lu(camera_queue_pick(&cq, CQ_INDEX, e)) : smp.index;
            smp.rindex = start ? lf_as_lu(camera_queue_pick(&cq, CQ_RINDEX, e)) : smp.rindex;
            prev_p = v3_sel(start, o, prev_p);
            L = v3_sel(start, v3_splat(LF(0.0f)), L);
            beta = v3_sel(start, v3_splat(LF(1.0f)), beta);
            coverage = start ? LF(0.0f) : coverage;
            prev_pdf = start ? LF(0.0f) : prev_pdf;
            prev_delta = start | prev_delta;
            eta_scale = start ? LF(1.0f) : eta_scale;
            cone = start ? LF(0.0f) : cone;
            depth = start ? LI(0) : depth;
            alive |= start;
            if (next_item - cq.qbase >= LANES) {   // half 0 used up: half 1 moves down, the next LANES samples in
                for (int f = 0; f < CQ_FIELDS; ++f) cq.f[f][0] = cq.f[f][1];
                cq.qbase += LANES;
                if (cq.qbase + LANES < end) CAMERA_QUEUE_FILL(cq, 1, cq.qbase + LANES);
            }
        }
        if (!lany(alive)) {
            while (sq.n > 0) shadow_trace(&sq, &geo, packet_mode, out_radiance);
            break;
        }
        const li first = alive & (depth == 0);

        lf t, hu, hv;
        li prim;
        const li hit = packet_closest(&geo, packet_mode, o, d, LF(RAY_TMAX_F), time, alive, &t, &hu, &hv, &prim);
        li done = alive & !hit;
        if (env_on) {
            const li miss = hide_emitters ? (done & !first) : done;  // hide_emitters: the camera ray sees no environment
            if (lany(miss)) {
                // the radiance and light-sampling pdf of the direction the path left along
                lv3 Le = v3_uni(env_Le);
                lf lpdf = LF(env_pdf);
                if (env_img.width > 0) {
                    Le = envmap_eval(&env_img, d);
                    lpdf = env_pmf * envmap_pdf(&env_img, d);
                }
                const lf w = (prev_delta | LMASK(!PATH_NEE)) ? LF(1.0f) : (PATH_MIS ? power_heuristic(prev_pdf, lpdf) : LF(0.0f));
                L = v3_sel(miss, v3_add(L, v3_scale(v3_mul(beta, Le), w)), L);
            }
        }
        li live = hit;   // lanes whose path goes on past this vertex
        lv4 aov0 = v4(LF(0.0f), LF(0.0f), LF(0.0f), LF(0.0f));
        lv3 albedo = v3_splat(LF(0.0f));
        lf aov1w = LF(0.0f);
        if (lany(hit)) {
#if defined(SCENE_MAPS) || defined(SCENE_MOTION)
            Surface s = surface_at_hit(&sd, o, d, t, hu, hv, prim);   // material_apply_maps sets its shading normal
#else
            const Surface s = surface_at_hit(&sd, o, d, t, hu, hv, prim);
#endif
#ifdef SCENE_MOTION
            surface_at_time(&sd, &s, prim, time);  // a moving triangle's normals at the sample's time
#endif
            const lv3 wo = v3_neg(d);   // unit: camera and BSDF directions are normalised
            coverage = (first & hit) ? LF(1.0f) : coverage;
            const li first_hit = first & hit;
            if (lany(first_hit)) {
                const lf z = LF(0.0f);
                aov0 = v4(first_hit ? t * v3_dot(d, v3_uni(cam.forward)) * depth_scale + cam.near_clip : z, first_hit ? s.ns.x : z,
                          first_hit ? s.ns.y : z, first_hit ? s.ns.z : z);
            }

            // 1. Emission reached by the BSDF sample (or the camera ray).
            const lv3 Le = surface_emission(&sd, &s, wo);
            const li emits = hit & v3_any_positive(Le) & (hide_emitters ? !first : LMASK(1));  // nor an emitting surface
            if (lany(emits)) {
                lf w = LF(1.0f);
                const li mis = emits & !prev_delta & (s.light >= 0) & LMASK(PATH_NEE);
                if (lany(mis)) {  // (the emitter's area and cone at the path's time: a moving light's)
                    const lf lpdf = light_pdf_at(&sd, mis ? s.light : LI(0), prev_p, s.p, s.ng, time);
                    w = mis ? (PATH_MIS ? power_heuristic(prev_pdf, lpdf) : LF(0.0f)) : w;
                }
                L = v3_sel(emits, v3_add(L, v3_scale(v3_mul(beta, Le), w)), L);
            }
            // hide_emitters: an emitting shape is invisible to camera rays, which go on through it as if it were not
            // there (Mitsuba 3.9.1's: its camera rays skip emitter shapes; bench/scene_fuzz.py round 6). The crossing
            // is no path vertex: the lane stays a camera ray (depth unchanged below) and its next hit is first again.
            const li pass = first & hit & LMASK(hide_emitters) & (s.light >= 0);
            live &= !pass & (depth + 1 < max_depth);

            // Orient the shading frame toward wo; one-sided materials are black from behind.
            Material m = scene_material(&sd, live ? s.material : LI(0));
            cone = cone >= 0.0f ? cone + t : cone;
            const lf footprint = cone > 0.0f ? (cone_parallel ? LF(cone_angle) : cone_angle * cone) : LF(0.0f);
            material_apply_texture(&sd, &m, &s, footprint, d);
#ifdef SCENE_MAPS
            const li mapped = live & ((m.flags & MAT_FLAG_MAPS) != 0);
            const li uv_frame = material_apply_maps(&sd, &m, &s, prim, hu, hv, footprint, d);
#endif
            const li first_live = first & live;
            if (lany(first_live)) {
                albedo = v3_sel(first_live, material_albedo(&m), albedo);
                aov1w = first_live ? LF(1.0f) : LF(0.0f);
            }
            const li front = v3_dot(s.ng, wo) > 0.0f;
            const lv3 ng = v3_sel(front, s.ng, v3_neg(s.ng));
            lv3 ns = v3_sel(front, s.ns, v3_neg(s.ns));
            const lf eta_rel = material_orient(&m, front);
            live &= front | ((m.flags & MAT_FLAG_TWO_SIDED) != 0);  // every two-sided-by-nature type has the flag
#ifdef SCENE_MAPS
            ns = shading_normal_fix(ns, ng, wo, mapped);
#endif
            const li ambient = live & (m.type == MAT_PHONG);  // Phong's non-physical ambient term (c2): emission-like
            if (lany(ambient)) L = v3_sel(ambient, v3_add(L, v3_mul(beta, m.c2)), L);
            ns = v3_sel(v3_dot(ns, wo) <= 0.0f, ng, ns);   // shading normal facing away: fall back to geometry
            lv3 tt, tb;
            onb_from_normal(ns, &tt, &tb);
#ifdef SCENE_MAPS
            if (lany(uv_frame)) material_uv_frame(&sd, &s, prim, hu, hv, ns, uv_frame, &tt, &tb);
#endif
            const lv3 wo_l = to_local(wo, tt, tb, ns);

            const VertexSamples u = sampler_vertex(&smp, depth);
            // 2. Next-event estimation (not for delta BSDFs: they cannot meet a sampled direction).
            const li nee = live & !material_is_delta(&m) & LMASK(PATH_NEE && sd.n_lights > 0);
            // Rough glass is sampled by light on both of its sides (nee_sample).
            const li through = m.type == MAT_ROUGH_DIELECTRIC;
            if (lany(nee)) {
                LightSample ls;
                lv3 wi_l, f, so, sdir;
                lf stmax;
                const li ok = nee & nee_sample(&sd, &m, s.p, ng, tt, tb, ns, wo_l, through, time, u.choose_light, u.light,
                                               &ls, &wi_l, &f, &so, &sdir, &stmax);
                if (lany(ok)) {
                    lf w = LF(1.0f);
                    const li mis = ok & !ls.delta;
                    if (lany(mis)) w = mis ? (PATH_MIS ? power_heuristic(ls.pdf, bsdf_pdf(&m, wo_l, wi_l)) : LF(1.0f)) : w;
                    const lv3 c = v3_scale(v3_mul(v3_mul(beta, f), ls.Le), w / ls.pdf);
                    shadow_push(&sq, lane_bits(ok), so, sdir, stmax, time, c, item);
                    if (sq.n >= LANES) shadow_trace(&sq, &geo, packet_mode, out_radiance);
                }
            }

            // 3. BSDF sampling of the next direction.
            BsdfSample bs;
            live &= bsdf_sample(&m, wo_l, u.choose_lobe, u.bsdf, eta_rel, &bs);
            const lv3 wi = to_world(bs.wi, tt, tb, ns);
            // A reflection must leave on wo's side of the geometry, a refraction on the other.
            const li refracted = bs.wi.z < 0.0f;
            live &= (v3_dot(wi, ng) > 0.0f) != refracted;
            beta = v3_sel(live, v3_mul(beta, bs.weight), beta);
            eta_scale = live ? eta_scale * (bs.eta * bs.eta) : eta_scale;
            prev_pdf = live ? bs.pdf : prev_pdf;
            // Next-event estimation samples wo's side only (nee_sample), except through rough glass,
            // so another refracted direction is reached by BSDF sampling alone: the emitter it
            // meets takes full weight, as after a delta lobe.
            prev_delta = live ? (bs.delta | (refracted & !through)) : prev_delta;
            cone = (live & bs.delta) ? cone : LF(-1.0f);
            prev_p = v3_sel(live, s.p, prev_p);

            // Russian roulette once the path has rr_depth segments (Mitsuba's rule).
            const li rr = live & (depth + 1 >= rr_depth);
            if (lany(rr)) {
                const lf q = lf_min(v3_max3(beta) * eta_scale, LF(0.95f));
                live &= !rr | (u.roulette < q);
                beta = v3_sel(rr & live, v3_scale(beta, 1.0f / q), beta);
            }
            live &= v3_any_positive(beta);
            o = v3_sel(live, offset_origin(s.p, ng, wi), o);
            d = v3_sel(live, wi, d);
            o = v3_sel(pass, offset_origin(s.p, s.ng, d), o);
            coverage = pass ? LF(0.0f) : coverage;   // what lies behind decides the pixel's coverage
            depth = pass ? depth - 1 : depth;        // (+1 below): the camera ray's depth is unchanged
            done |= hit & !live & !pass;
        }

        // First-hit AOVs, once per path.
        if (lany(first)) {
            lf_lanes a0, a1, a2, a3, b0, b1, b2, b3;
            li_lanes it;
            a0.v = aov0.x; a1.v = aov0.y; a2.v = aov0.z; a3.v = aov0.w;
            b0.v = albedo.x; b1.v = albedo.y; b2.v = albedo.z; b3.v = aov1w;
            it.v = item;
            for (int bits = lane_bits(first); bits; bits &= bits - 1) {
                const int l = __builtin_ctz(bits);
                out_aov0[it.a[l]] = (float4)(a0.a[l], a1.a[l], a2.a[l], a3.a[l]);
                out_aov1[it.a[l]] = (float4)(b0.a[l], b1.a[l], b2.a[l], b3.a[l]);
            }
        }
        // Finished paths add their radiance to their shadow rays': a NaN or infinity
        // would poison every pixel its filter reaches, so such a part is dropped.
        if (lany(done)) {
            L = v3_sel(v3_all_finite(L), L, v3_splat(LF(0.0f)));
            lf_lanes r, g, b, c;
            li_lanes it;
            r.v = L.x; g.v = L.y; b.v = L.z; c.v = coverage;
            it.v = item;
            for (int bits = lane_bits(done); bits; bits &= bits - 1) {
                const int l = __builtin_ctz(bits);
                out_radiance[it.a[l]] += (float4)(r.a[l], g.a[l], b.a[l], c.a[l]);
            }
            alive &= !done;
        }
        depth += 1;
    }
}
