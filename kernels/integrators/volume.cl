// Volume compositing: emission-absorption ray marching through a density grid.
//
// One work-item per (pixel, sample) of a tile pass, with the path tracer's
// outputs (radiance + coverage, film position, AOVs), so the film is shared.
// The discretised emission-absorption volume rendering equation (Max 1995, "Optical
// models for direct volume rendering"; Engel et al., Real-Time Volume Graphics, ch. 1),
// composited front to back:
//   the camera ray is cut into segments of length step (the last one shorter)
//   from where it enters the grid's box to where it leaves it or meets an
//   opaque surface; segment k (length len_k) is sampled once, at the fraction
//   u of its length (u jittered per sample, or 1/2), where
//     density  d = density_scale * trilinear(grid)
//     (rgb, a) = transfer(d)
//     alpha    = 1 - (1 - a)^(len_k / reference_step)      (opacity correction)
//     C += (1 - A) alpha c,   A += (1 - A) alpha           (c = rgb, or shaded rgb)
//   stopping once A >= termination (early ray termination).
// Behind the volume: an opaque surface (coverage 1) shaded by its own emission
// plus one light sample of next-event estimation (shadow ray against the
// surfaces, and through the volume: times its transmittance prod (1 - alpha_k)
// over the same segments at their midpoints, unless `shadows` is 0), or a
// headlight when the scene has no lights; delta materials shade as diffuse of
// their albedo. (The volume's own gradient shading is not shadowed.) A ray that meets
// no surface adds the environment radiance and has coverage A.
// AOVs: depth and normal where A first reaches 1/2 (gradient normal facing
// the viewer), else the surface's; albedo = the composited unshaded colour.
// Samples in 4^3-voxel blocks where the transfer function is 0 are skipped
// (empty-space skipping; the image is the same, see grid_trilinear.cl).
// Motion blur (an open camera.shutter): each camera sample has one time over the shutter, the path
// integrator's (VOLUME_TIME_DIM = PATH_TIME_DIM: sample i of a pixel has it whatever the tile, and a
// path render of the scene sees the same time there); the camera ray is the camera's at that time, the
// ray and every shadow ray are traced through the BVH at it (moving shapes where they are then, a moving
// triangle's normals then), next-event estimation samples a moving emitter where it is then and a keyed
// point, spot or directional light in its state then, and the gradient shading's point lights are
// theirs then. The volume itself holds still (the scene contract refuses tracks on it). Built without
// -DSCENE_MOTION (nothing moves) the time reaches only the BVH, whose still records ignore it, and a
// moving camera: a static scene keeps the bits of a closed shutter.
// out_aov1.w holds the number of segments marched, skipped ones included (the film replaces the w of
// the AOV sums by the sample count, so it is free; bench/volume.py reads it).
#include "scene/scene_data.cl"
#include "lights/light.cl"
#include "camera/camera.cl"
#include "camera/camera_motion.cl"
#include "sampling/sobol_owen.cl"
#include "volumes/grid_trilinear.cl"
#include "volumes/transfer_function.cl"

#define VOLUME_DEPTH_OPACITY 0.5f
#define VOLUME_MAX_SEGMENTS 140000
// The sampler dimension of a sample's time over the shutter: the path integrator's PATH_TIME_DIM.
#define VOLUME_TIME_DIM 0xFFFFu

typedef struct {
    float ambient, kd, ks, exponent;
    __global const float4* lights;   // per point light: (position, 0), (intensity rgb, 0)
    int n_lights;
#ifdef SCENE_MOTION
    const SceneData* sd;             // keyed point lights' states over the shutter
    float time;
#endif
} VolumeShade;

#ifdef SCENE_MOTION
// The light record index of point light i, j the one of point light i - 1 (or -1): point lights keep the
// scene's order among the records (worker/light_keys.py record_order), after the emitters'.
inline int volume_next_point_record(const SceneData* sd, int j) {
    for (++j; j < sd->n_lights; ++j)
        if (light_head(sd, j).type == LIGHT_POINT) return j;
    return -1;
}
#endif

// Blinn-Phong of colour rgb at world point x with normal n (facing v, the direction to the eye).
inline float3 volume_shade(const VolumeShade* sh, float3 rgb, float3 x, float3 n, float3 v) {
    float3 out = sh->ambient * rgb;
    int headlight = sh->n_lights == 0;
    int count = headlight ? 1 : sh->n_lights;
#ifdef SCENE_MOTION
    int rec = -1;
#endif
    for (int i = 0; i < count; ++i) {
        float3 l, E;
        if (headlight) {
            l = v;
            E = (float3)(1.0f);
        } else {
            float3 lp = sh->lights[2 * i].xyz, I = sh->lights[2 * i + 1].xyz;
#ifdef SCENE_MOTION
            rec = volume_next_point_record(sh->sd, rec);
            if (rec >= 0 && (light_head(sh->sd, rec).flags & PRIM_FLAG_MOVING)) {  // a keyed light: its state then
                const MovingPointLight ml = light_moving_point_light(sh->sd, rec, sh->time, 1);
                lp = ml.p;
                I = ml.Le;
            }
#endif
            float3 dl = lp - x;
            float d2 = dot(dl, dl);
            if (d2 <= 0.0f) continue;
            l = dl * rsqrt(d2);
            E = I / d2;
        }
        float nl = dot(n, l);
        if (nl <= 0.0f) continue;
        float3 h = normalize(l + v);
        float nh = dot(n, h);
        float spec = nh > 0.0f ? vol_pow01(fmin(nh, 1.0f), sh->exponent) : 0.0f;
        out += E * (sh->kd * nl * rgb + sh->ks * spec);
    }
    return out;
}

// World-space normal -grad(d), turned toward v; v itself where the gradient vanishes.
inline float3 volume_normal(const VolumeGrid* g, float3 p, float4 a0, float4 a1, float4 a2, float3 v) {
    float3 gv = grid_gradient(g, p);
    // d_world(x) = d_voxel(A x + b): grad_world = A^T grad_voxel.
    float3 gw = gv.x * a0.xyz + gv.y * a1.xyz + gv.z * a2.xyz;
    float len2 = dot(gw, gw);
    if (!(len2 > 0.0f)) return v;
    float3 n = -gw * rsqrt(len2);
    return dot(n, v) < 0.0f ? -n : n;
}

// The volume as the marches see it: grid, transfer function, world -> voxel map.
typedef struct {
    VolumeGrid g;
    TransferTable tf;
    Occupancy occ;
    float4 w2v0, w2v1, w2v2;
    float density_scale, step, inv_reference_step;
    int skip_empty;
    int shadows;
} VolumeMedium;

// The segments of one ray o + t d (world t) through the grid's box up to t_end,
// sampled at the fraction u of each; empty 4^3 blocks are jumped over.
typedef struct {
    float3 ov, dv, inv_dv;   // the ray in voxel-centre coordinates
    float t0, t1, u;
    int k, n_seg;
} VolumeMarch;

inline int march_begin(VolumeMarch* m, const VolumeMedium* vm, float3 o, float3 d, float t_end, float u) {
    m->ov = (float3)(dot(vm->w2v0.xyz, o) + vm->w2v0.w, dot(vm->w2v1.xyz, o) + vm->w2v1.w, dot(vm->w2v2.xyz, o) + vm->w2v2.w);
    m->dv = (float3)(dot(vm->w2v0.xyz, d), dot(vm->w2v1.xyz, d), dot(vm->w2v2.xyz, d));
    m->inv_dv = (float3)(1.0f / (fabs(m->dv.x) > 1e-30f ? m->dv.x : 1e-30f),
                         1.0f / (fabs(m->dv.y) > 1e-30f ? m->dv.y : 1e-30f),
                         1.0f / (fabs(m->dv.z) > 1e-30f ? m->dv.z : 1e-30f));
    m->u = u;
    m->k = m->n_seg = 0;
    float3 lo = (float3)(-0.5f), hi = vm->g.hi + 0.5f;
    if (!box_span(m->ov, m->dv, lo, hi, &m->t0, &m->t1)) return 0;
    m->t0 = fmax(m->t0, 0.0f);
    m->t1 = fmin(m->t1, t_end);
    if (!(m->t1 > m->t0)) return 0;
    float span = (m->t1 - m->t0) / vm->step;
    int n_seg = (int)span;
    if ((float)n_seg < span) n_seg += 1;
    m->n_seg = n_seg > VOLUME_MAX_SEGMENTS ? VOLUME_MAX_SEGMENTS : n_seg;
    return 1;
}

// The next sample that may be visible: its world t, its segment's length, its voxel
// position and the segment's opacity; 0 when the march is over.
inline int march_next(VolumeMarch* m, const VolumeMedium* vm, float* t, float* len, float3* p, float4* c,
                      float* alpha) {
    while (m->k < m->n_seg) {
        float ts = m->t0 + (float)m->k * vm->step;
        *len = fmin(vm->step, m->t1 - ts);
        *t = ts + m->u * *len;
        *p = m->ov + *t * m->dv;
        int3 blk;
        if (vm->skip_empty && !block_occupied(&vm->g, &vm->occ, *p, &blk)) {
            // Jump to (at most one step before) the sample that leaves the block; the
            // landing sample is checked again, so rounding can never skip a visible one.
            float ahead = (block_exit(&vm->occ, blk, m->ov, m->inv_dv) - m->t0) / vm->step - m->u;
            int next = ahead < (float)m->n_seg ? (int)ahead : m->n_seg;
            m->k = next > m->k ? next : m->k + 1;
            continue;
        }
        ++m->k;
        *c = transfer_lookup(&vm->tf, vm->density_scale * grid_trilinear(&vm->g, *p));
        if (c->w <= 0.0f) continue;
        *alpha = opacity_correct(c->w, *len < vm->step ? *len * vm->inv_reference_step : vm->step * vm->inv_reference_step);
        return 1;
    }
    return 0;
}

// Transmittance of the volume along o + t d (d unit) for t < tmax: prod (1 - alpha_k)
// at the segments' midpoints; 0 once it falls below 1e-4.
inline float volume_transmittance(const VolumeMedium* vm, float3 o, float3 d, float tmax) {
    VolumeMarch m;
    if (!vm->shadows || !march_begin(&m, vm, o, d, tmax, 0.5f)) return 1.0f;
    float T = 1.0f, t, len, alpha;
    float3 p;
    float4 c;
    while (march_next(&m, vm, &t, &len, &p, &c, &alpha)) {
        T *= 1.0f - alpha;
        if (T < 1e-4f) return 0.0f;
    }
    return T;
}

// Radiance leaving an opaque surface toward the eye (see the header).
inline float3 surface_radiance(const SceneGeometry* geo, const SceneData* sd, const VolumeMedium* vm, const Ray* ray,
                               const Surface* s, float cone_width, float time, Sampler* smp, float3* albedo) {
    float3 wo = -ray->d;
    float3 L = surface_emission(sd, s, wo);
    Material m = material_load(sd->materials, s->material);
    material_apply_texture(sd, &m, s, cone_width, ray->d);
    *albedo = material_albedo(&m);
    if (material_is_delta(&m)) {
        m.type = MAT_DIFFUSE;
        m.c0 = *albedo;
        m.flags = MAT_FLAG_TWO_SIDED;
    }
    int front = dot(s->ng, wo) > 0.0f;
    if (!front && !(m.flags & MAT_FLAG_TWO_SIDED)) return L;
    float3 ng = front ? s->ng : -s->ng;
    float3 ns = front ? s->ns : -s->ns;
    if (dot(ns, wo) <= 0.0f) ns = ng;
    if (sd->n_lights == 0) {
        // Headlight: irradiance pi from the eye, so a white diffuse surface facing it is 1.
        return L + *albedo * dot(ns, wo);
    }
    float3 tt, tb;
    onb_from_normal(ns, &tt, &tb);
    float3 wo_l = to_local(wo, tt, tb, ns);
    float4 u1d = sampler_next_4x1d(smp);
    float2 u2 = sampler_next_2d(smp);
    LightSample ls;
    float3 wi_l, f;
    Ray shadow;
    if (nee_sample(sd, &m, s->p, ng, tt, tb, ns, wo_l, 0, time, u1d.x, u2, &ls, &wi_l, &f, &shadow.o, &shadow.d, &shadow.tmax) &&
        !scene_occluded_at(geo, &shadow, time)) {
        float dl = length(shadow.d);
        L += f * ls.Le / ls.pdf * volume_transmittance(vm, shadow.o, shadow.d / dl, shadow.tmax * dl);
    }
    return L;
}

__kernel void volume_render(
    GEOMETRY_PARAMS,
    SCENE_DATA_PARAMS,
    CAMERA_TILE_PARAMS,
    uint seed, int jitter,
    __global const float* restrict grid_data, int4 grid_dims,
    float4 w2v0, float4 w2v1, float4 w2v2,        // world -> voxel-centre coordinates, rows of [A | b]
    __global const float4* restrict tf_table, int tf_n, float tf_d0, float tf_scale,
    float density_scale, float step, float inv_reference_step, float termination,
    int shading, float4 shade_params,             // ambient, kd, ks, exponent
    __global const float4* restrict vlights, int n_vlights,
    __global const uchar* restrict occ_data, int4 occ_dims, int skip_empty, int shadows,
    SAMPLE_PARAMS)                                // aov1: albedo rgb, segments marched
{
    int gid = get_global_id(0);
    int tile_pixels = tile_w * tile_h;
    if (gid >= tile_pixels * n_samples) return;
    const SceneGeometry geo = scene_geometry(GEOMETRY_PARAMS_ARGS);
    SceneData sd = scene_data(SCENE_DATA_PARAMS_ARGS);

    // Dimensions: 0-1 film position, 2 first-step offset, 3-5 the surface's light sample.
    Camera cam = CAMERA_OF_PARAMS();
    Sampler smp;
    float2 film;
    Ray ray = camera_path_ray(&cam, gid, tile_x0, tile_y0, tile_w, tile_h, sample0, film_w, seed, 0u, jitter, &smp, &film);
    float u_offset = jitter ? sampler_next_1d(&smp) : 0.5f;
    smp.dim = 3u;
    // the sample's time over the shutter (a number of its own key, as the path integrator draws it)
    const float time = uint_to_unit_float(sampler_hash(&smp, VOLUME_TIME_DIM, 13u));
    const CameraMotion cam_motion = CAMERA_MOTION_OF_PARAMS();
    if (cam_motion.keys > 0) ray.d = camera_primary_at(&cam, &cam_motion, film, time, &smp, &ray.o);  // the camera then
    float inv_fwd = rsqrt(dot(cam.forward, cam.forward));
    float depth_scale = dot(ray.d, cam.forward) * inv_fwd;   // distance along the ray -> depth
    float3 v = -ray.d;

    Hit hit;
    int surface = scene_intersect_at(&geo, &ray, time, &hit);
    float t_end = surface ? hit.t : RAY_TMAX_F;

    VolumeMedium vm;
    vm.g = grid_make(grid_data, grid_dims);
    vm.tf.table = tf_table; vm.tf.n = tf_n; vm.tf.d0 = tf_d0; vm.tf.scale = tf_scale;
    vm.occ.occ = occ_data; vm.occ.bnx = occ_dims.x; vm.occ.bny = occ_dims.y; vm.occ.bnz = occ_dims.z;
    vm.w2v0 = w2v0; vm.w2v1 = w2v1; vm.w2v2 = w2v2;
    vm.density_scale = density_scale; vm.step = step; vm.inv_reference_step = inv_reference_step;
    vm.skip_empty = skip_empty; vm.shadows = shadows;
    VolumeShade sh;
    sh.ambient = shade_params.x; sh.kd = shade_params.y; sh.ks = shade_params.z; sh.exponent = shade_params.w;
    sh.lights = vlights; sh.n_lights = n_vlights;
#ifdef SCENE_MOTION
    sh.sd = &sd; sh.time = time;
#endif

    float3 C = (float3)(0.0f);
    float3 albedo = (float3)(0.0f);
    float A = 0.0f;
    float4 aov0 = (float4)(0.0f);
    int depth_set = 0;
    int marched = 0;
    VolumeMarch m;
    if (march_begin(&m, &vm, ray.o, ray.d, t_end, u_offset)) {
        float t, len, alpha;
        float3 p;
        float4 c;
        while (march_next(&m, &vm, &t, &len, &p, &c, &alpha)) {
            float3 rgb = c.xyz;
            float3 col = rgb;
            float3 n = (float3)(0.0f);
            int need_normal = !depth_set && A + (1.0f - A) * alpha >= VOLUME_DEPTH_OPACITY;
            if (shading || need_normal) n = volume_normal(&vm.g, p, w2v0, w2v1, w2v2, v);
            if (shading) col = volume_shade(&sh, rgb, ray.o + t * ray.d, n, v);
            float w = (1.0f - A) * alpha;
            C += w * col;
            albedo += w * rgb;
            A += w;
            if (need_normal) {
                aov0 = (float4)(t * depth_scale + cam.near_clip, n);
                depth_set = 1;
            }
            if (A >= termination) break;
        }
        marched = m.k;
    }

    int terminated = A >= termination;
    float coverage = A;
    if (surface) {
        coverage = 1.0f;
        Surface s = surface_at(&sd, &ray, &hit);
#ifdef SCENE_MOTION
        surface_at_time(&sd, &s, hit.prim, time);  // a moving triangle's normals at the sample's time
#endif
        if (!depth_set) aov0 = (float4)(hit.t * depth_scale + cam.near_clip, s.ns);  // from the near plane
        if (!terminated) {
            float3 a_s;
            // the pixel's ray cone where it meets the surface (texture level of detail)
            float cone_width = 2.0f * length(cam.up) / (float)film_h * (cam.type == CAMERA_ORTHOGRAPHIC ? 1.0f : hit.t);  // parallel rays: constant
            float3 Ls = surface_radiance(&geo, &sd, &vm, &ray, &s, cone_width, time, &smp, &a_s);
            C += (1.0f - A) * Ls;
            albedo += (1.0f - A) * a_s;
        }
    } else if (!terminated) {
        C += (1.0f - A) * environment_radiance(&sd);
    }

    if (!all(isfinite(C))) C = (float3)(0.0f);
    out_radiance[gid] = (float4)(C, coverage);
    out_film[gid] = film;
    out_aov0[gid] = aov0;
    out_aov1[gid] = (float4)(albedo, (float)marched);
}
