// Bidirectional path tracing (Veach 1997, ch. 10; the structure of pbrt-v3's
// BDPTIntegrator, §16.3): where a bdpt pixel sample's radiance is computed.
//
// Each work-item is one camera sample (pixel, sample index), and it traces one
// light subpath of its own (the same sampler, other dimensions): the light paths
// of a tile are a function of the tile's pixels and samples only, so a tile's
// light image is deterministic wherever it runs.
//   1. camera subpath z_0 (the pinhole) .. z_{nc-1}, light subpath y_0 (on a light)
//      .. y_{nl-1}: BSDF-sampled random walks without Russian roulette, each vertex
//      keeping the area densities of being reached forward (pdf_fwd) and from the
//      other end (pdf_rev); both are 0 across a delta bounce;
//   2. every strategy (s, t): s light vertices and t camera vertices, a path of
//      s + t - 1 segments <= max_depth (max_depth counts segments, camera ray = 1):
//        s = 0   the camera subpath's last vertex is an emitter;
//        s = 1   a fresh point on a light, sampled from z_{t-1} (next-event estimation);
//        t = 1   y_{s-1} connected to the camera: light tracing, a splat anywhere on the film;
//        else    y_{s-1} and z_{t-1} connected by a shadow ray;
//   3. each contribution weighted by the power heuristic over all strategies that
//      could have made the same path (pbrt-v3's MISWeight with squared ratios).
// Contributions with t >= 2 are the sample's radiance (filtered like the path
// tracer's); t = 1 contributions are written to the splat buffers at their film
// position (one slot per light vertex), which the host adds into the tile's
// light image (worker/integrators/bdpt.py).
//
// Motion blur (an open camera.shutter): each camera sample has one time over the
// shutter, from the path integrator's own dimension (BDPT_TIME_DIM: sample i of a pixel
// has it whatever the tile), and both of its subpaths live at that time: every ray and
// shadow ray is traced through the BVH at it, a moving triangle's normals are those at
// it, a light subpath or a next-event estimate starts on a moving emitter where the
// emitter is then (the light motion table: lights/light.cl light_moving_point) and on a
// keyed point or spot light in its state then (light_moving_point_light), and the
// densities of the MIS weights take the emitter's area and the spot's cone at the time
// (bdpt_light_area, bdpt_point_state). Built without -DSCENE_MOTION (no shape moves) the
// time reaches only the BVH, whose still records ignore it, and a moving camera: a static
// scene keeps the bits of a closed shutter.
// A camera that moves over the shutter is the pinhole at the time (bdpt_camera_at): the
// camera subpath starts there, and light tracing connects to it, projects onto its film
// and takes its importance.
//
// Debug (tests): strategy_s >= 0 renders the one strategy (strategy_s, strategy_t),
// unweighted: each such image alone is an unbiased estimate of the light that
// strategy can carry.
//
// Supported: every non-delta BSDF that reflects only (diffuse, Blinn-Phong, the
// microfacet conductor, plastic and glTF PBR), the delta ones (mirror, conductor,
// dielectric, thin dielectric: no connection at their vertices),
// triangle and sphere emitters, point and spot lights, the pinhole camera. The
// scene contract refuses the rest for bdpt (service/scene/bdpt_support.py).
#include "scene/scene_data.cl"
#include "lights/light.cl"
#include "camera/camera.cl"
#include "camera/camera_motion.cl"
#include "sampling/sobol_owen.cl"

#ifndef BDPT_MAX_DEPTH
#define BDPT_MAX_DEPTH 8
#endif
#define BDPT_CAMERA_VERTICES (BDPT_MAX_DEPTH + 1)
#define BDPT_LIGHT_VERTICES BDPT_MAX_DEPTH

// Sampler dimensions: the camera walk's vertex k uses CAMERA_DIM + 4 k .., the light
// walk's LIGHT_DIM + 4 k .., the light's start LIGHT_START_DIM, and next-event
// estimation at camera vertex k NEE_DIM + 2 k ..: disjoint, whatever the depths.
#define BDPT_CAMERA_DIM 2u
#define BDPT_LIGHT_START_DIM 0x10000000u
#define BDPT_LIGHT_DIM 0x10000010u
#define BDPT_NEE_DIM 0x20000000u
// The sample's time over the shutter: the path integrator's PATH_TIME_DIM (integrators/path.cl), so
// that a bdpt and a path render of one scene see the same time in each pixel sample.
#define BDPT_TIME_DIM 0xFFFFu

#define VERTEX_CAMERA 0
#define VERTEX_LIGHT 1
#define VERTEX_SURFACE 2

typedef struct {
    float3 p;
    float3 ng;        // geometric normal: the front (emitting) side; a camera's: its forward axis
    float3 ns;        // shading normal, in ng's hemisphere
    float3 beta;      // throughput of the subpath up to and including this vertex
    float pdf_fwd;    // area density of reaching this vertex from its subpath's start
    float pdf_rev;    // area density of reaching it from the other end
    int kind;         // VERTEX_*
    int delta;        // a delta BSDF (no connection can end here)
    int on_surface;   // has a normal that area densities take a cosine of
    int light;        // light index of a light vertex or an emitting surface, else -1
    int emission;     // emission index of a surface, or -1
    int flags;        // the primitive's PRIM_FLAG_* bits
    Material m;
} PathVertex;

inline float remap0(float x) { return x != 0.0f ? x : 1.0f; }

// The area density at `to` of a solid-angle density `pdf` of leaving `from` toward it.
inline float convert_density(const PathVertex* from, float pdf, const PathVertex* to) {
    float3 w = to->p - from->p;
    float d2 = dot(w, w);
    if (!(d2 > 0.0f)) return 0.0f;
    if (to->on_surface) pdf *= fabs(dot(to->ng, w)) * rsqrt(d2);
    return pdf / d2;
}

// The area the camera's film spans at unit distance along its axis (pbrt's A).
inline float camera_film_area(const Camera* cam) {
    float f2 = dot(cam->forward, cam->forward);
    return 4.0f * length(cam->right) * length(cam->up) / f2;
}

// The pinhole of a camera that moves over the shutter (its keys m: camera/camera_motion.cl) at time u: the
// look-at frame camera_primary_at forms there, right and up pre-scaled as a still pinhole's (camera/pinhole.cl).
inline Camera bdpt_camera_at(const Camera* c, const CameraMotion* m, float u) {
    const int segs = m->keys - 1;
    const float x = u * (float)segs;
    int j = min(max((int)x, 0), segs - 1);
    const float f = x - (float)j;
    const int r0 = CAMERA_MOTION_KEY_ROWS * j, r1 = r0 + CAMERA_MOTION_KEY_ROWS;
    const float4 eye0 = m->rows[r0], eye1 = m->rows[r1];
    const float3 eye = camera_motion_lerp3(eye0, eye1, f);
    const float3 target = camera_motion_lerp3(m->rows[r0 + 1], m->rows[r1 + 1], f);
    const float3 hint = camera_motion_lerp3(m->rows[r0 + 2], m->rows[r1 + 2], f);
    const float3 g = normalize(target - eye);
    const float3 right = normalize(cross(g, hint));
    const float sy = tan(camera_motion_lerp1(eye0.w, eye1.w, f));
    Camera out = *c;
    out.origin = eye;
    out.forward = g;
    out.right = right * (sy * (c->inv_h / c->inv_w));
    out.up = cross(right, g) * sy;
    out.shift_x = camera_motion_lerp1(m->rows[r0 + 3].x, m->rows[r1 + 3].x, f);  // the film's shift then
    out.shift_y = camera_motion_lerp1(m->rows[r0 + 3].y, m->rows[r1 + 3].y, f);
    return out;
}

// The film position (pixels) that direction w (unit, from the camera) reaches; 0 if off the film
// (camera_direction's inverse: the screen position less the film's shift).
inline int camera_raster(const Camera* cam, float3 w, float2* film) {
    float3 f = cam->forward, r = cam->right, u = cam->up;
    float zf = dot(w, f) / dot(f, f);
    if (!(zf > 0.0f)) return 0;
    float sx = dot(w, r) / dot(r, r) / zf - cam->shift_x;
    float sy = dot(w, u) / dot(u, u) / zf - cam->shift_y;
    if (!(sx >= -1.0f && sx < 1.0f && sy > -1.0f && sy <= 1.0f)) return 0;
    film->x = 0.5f * (sx + 1.0f) / cam->inv_w;
    film->y = 0.5f * (1.0f - sy) / cam->inv_h;
    return 1;
}

// Solid-angle density of the pinhole's ray along w (unit): 1 / (A cos^3) on the film.
inline float camera_pdf_dir(const Camera* cam, float3 w) {
    float2 film;
    if (!camera_raster(cam, w, &film)) return 0.0f;
    float c = dot(w, normalize(cam->forward));
    return 1.0f / (camera_film_area(cam) * c * c * c);
}

// The world-space shading frame of surface vertex v seen from direction w (unit):
// the normals flipped to w's side. Returns 0 where the material is black from that side.
inline int vertex_frame(const PathVertex* v, float3 w, Material* m, float3* ng, float3* ns, float3* tt, float3* tb) {
    int front = dot(v->ng, w) > 0.0f;
    *m = v->m;
    material_orient(m, front);
    if (!front && !(m->flags & MAT_FLAG_TWO_SIDED)) return 0;
    *ng = front ? v->ng : -v->ng;
    *ns = front ? v->ns : -v->ns;
    if (dot(*ns, w) <= 0.0f) *ns = *ng;
    onb_from_normal(*ns, tt, tb);
    return 1;
}

// pbrt-v3's correction of importance transport for shading normals (16.1).
inline float shading_correction(float3 wo, float3 wi, float3 ns, float3 ng) {
    float den = fabs(dot(wo, ng)) * fabs(dot(wi, ns));
    return den > 0.0f ? fabs(dot(wo, ns)) * fabs(dot(wi, ng)) / den : 0.0f;
}

// f(wo, wi) |cos theta_i| at surface vertex v (world unit directions); importance: the
// light subpath's adjoint (shading-normal correction). 0 for delta BSDFs and for
// directions on opposite sides (the supported non-delta BSDFs only reflect).
inline float3 vertex_eval(const PathVertex* v, float3 wo, float3 wi, int importance) {
    if (v->delta) return (float3)(0.0f);
    if ((dot(v->ng, wo) > 0.0f) != (dot(v->ng, wi) > 0.0f)) return (float3)(0.0f);
    Material m;
    float3 ng, ns, tt, tb;
    if (!vertex_frame(v, wo, &m, &ng, &ns, &tt, &tb)) return (float3)(0.0f);
    float3 f = bsdf_eval(&m, to_local(wo, tt, tb, ns), to_local(wi, tt, tb, ns));
    if (importance) f *= shading_correction(wo, wi, ns, ng);
    return f;
}

// The light of light index `light`: whether it is a point (or spot) light.
inline int light_is_delta(const SceneData* sd, int light) {
    int type = light_head(sd, light).type;
    return type == LIGHT_POINT || type == LIGHT_SPOT;
}

// The area of emitter `light` (its head h) at `time`: a moving triangle's, disk's or sphere's then.
inline float bdpt_light_area(const SceneData* sd, int light, const LightHead* h, float time) {
#ifdef SCENE_MOTION
    if (h->flags & PRIM_FLAG_MOVING) {
        if (h->type == LIGHT_TRIANGLE || h->type == LIGHT_DISK)
            return light_moving_area(sd, light, h->type == LIGHT_DISK, time, 1);
        if (h->type == LIGHT_SPHERE) {
            const float r = light_moving_sphere(sd, light, time, 1).w;
            return 4.0f * PI_F * r * r;
        }
    }
#endif
    return h->area;
}

// A point or spot light's (position, cos_outer), (axis, cos_inner) and intensity at `time`: a keyed one's then.
inline void bdpt_point_state(const SceneData* sd, int light, const LightHead* h, float time, float4* pc, float4* dc,
                             float3* Le) {
    *pc = sd->lights[LIGHT_REC_FLOAT4S * light + LIGHT_REC_POSITION / 4];
    *dc = sd->lights[LIGHT_REC_FLOAT4S * light + LIGHT_REC_DIRECTION / 4];
    *Le = h->Le;
#ifdef SCENE_MOTION
    if (h->flags & PRIM_FLAG_MOVING) {
        const MovingPointLight ml = light_moving_point_light(sd, light, time, 1);
        *pc = (float4)(ml.p, ml.cos_outer);
        *dc = (float4)(ml.axis, ml.cos_inner);
        *Le = ml.Le;
    }
#endif
}

// Solid-angle density of light vertex v (or emitting surface) emitting along w (unit), at `time`.
inline float light_pdf_dir(const SceneData* sd, const PathVertex* v, float3 w, float time) {
    if (v->light < 0) return 0.0f;
    LightHead h = light_head(sd, v->light);
    if (h.type == LIGHT_POINT) return INV_4PI_F;
    if (h.type == LIGHT_SPOT) {
        float4 pc, dc;
        float3 Le;
        bdpt_point_state(sd, v->light, &h, time, &pc, &dc, &Le);
        return dot(dc.xyz, w) > pc.w ? 1.0f / (TWO_PI_F * (1.0f - pc.w)) : 0.0f;
    }
    float c = dot(v->ng, w);
    if (h.flags & PRIM_FLAG_EMIT_TWO_SIDED) return fabs(c) * (0.5f * INV_PI_F);
    return c > 0.0f ? c * INV_PI_F : 0.0f;
}

// Area density at `next` of light vertex v emitting toward it (pbrt's PdfLight).
inline float light_pdf_area(const SceneData* sd, const PathVertex* v, const PathVertex* next, float time) {
    float3 w = next->p - v->p;
    float d2 = dot(w, w);
    if (!(d2 > 0.0f)) return 0.0f;
    float pdf = light_pdf_dir(sd, v, w * rsqrt(d2), time) / d2;
    if (next->on_surface) pdf *= fabs(dot(next->ng, w)) * rsqrt(d2);
    return pdf;
}

// Area density of choosing v's point as a light subpath's start (pbrt's PdfLightOrigin):
// pmf / area on an emitter (its area at `time`); 0 for point lights (a delta position).
inline float light_origin_pdf(const SceneData* sd, const PathVertex* v, float time) {
    if (v->light < 0) return 0.0f;
    LightHead h = light_head(sd, v->light);
    if (!LIGHT_IS_AREA(h.type)) return 0.0f;
    const float area = bdpt_light_area(sd, v->light, &h, time);
    return area > 0.0f ? h.pmf / area : 0.0f;
}

// Area density at `next` of sampling it from v, which was reached from `prev` (pbrt's Vertex::Pdf).
inline float vertex_pdf(const SceneData* sd, const Camera* cam, const PathVertex* v, const PathVertex* prev,
                        const PathVertex* next, float time) {
    if (v->kind == VERTEX_LIGHT) return light_pdf_area(sd, v, next, time);
    float3 wn = next->p - v->p;
    if (!(dot(wn, wn) > 0.0f)) return 0.0f;
    wn = normalize(wn);
    float pdf = 0.0f;
    if (v->kind == VERTEX_CAMERA) {
        pdf = camera_pdf_dir(cam, wn);
    } else {
        if (v->delta || prev == 0) return 0.0f;
        float3 wp = normalize(prev->p - v->p);
        if ((dot(v->ng, wp) > 0.0f) != (dot(v->ng, wn) > 0.0f)) return 0.0f;
        Material m;
        float3 ng, ns, tt, tb;
        if (!vertex_frame(v, wp, &m, &ng, &ns, &tt, &tb)) return 0.0f;
        pdf = bsdf_pdf(&m, to_local(wp, tt, tb, ns), to_local(wn, tt, tb, ns));
    }
    return convert_density(v, pdf, next);
}

// A uniform point on the area of emitter `light` (triangle, disk or sphere) at `time` and its emitting normal.
inline void light_area_point(const SceneData* sd, int light, const LightHead* h, float2 u, float time, float3* p, float3* n) {
#ifdef SCENE_MOTION
    if ((h->flags & PRIM_FLAG_MOVING) && (h->type == LIGHT_TRIANGLE || h->type == LIGHT_DISK)) {
        float area;
        light_moving_point(sd, light, h->type == LIGHT_DISK, time, 1, u, p, n, &area);
        return;
    }
#endif
    if (h->type == LIGHT_TRIANGLE) {
        light_triangle_point(sd, light, h->index, u, p, n);
    } else if (h->type == LIGHT_DISK) {
        light_disk_point(sd, light, h->index, u, p, n);
    } else {
        float4 sph = light_sphere(sd, light, h->index);
#ifdef SCENE_MOTION
        if (h->flags & PRIM_FLAG_MOVING) sph = light_moving_sphere(sd, light, time, 1);
#endif
        *n = square_to_uniform_sphere(u);
        *p = sph.xyz + sph.w * *n;
        if (h->flags & PRIM_FLAG_FLIPPED) *n = -*n;
    }
}

// The start of a light subpath: y_0 and the first ray; *beta the throughput of y_1
// (Le cos / (pmf p_A p_omega)), *pdf_dir the direction's solid-angle density.
inline int light_subpath_start(const SceneData* sd, float u_sel, float2 u_pos, float2 u_dir, float time, PathVertex* y0,
                               Ray* ray, float3* beta, float* pdf_dir) {
    if (sd->n_lights == 0) return 0;
    int light = light_select(sd, u_sel);
    LightHead h = light_head(sd, light);
    if (!(h.pmf > 0.0f)) return 0;
    y0->kind = VERTEX_LIGHT;
    y0->delta = 0;
    y0->light = light;
    y0->emission = -1;
    y0->flags = h.flags;
    y0->beta = h.Le;
    y0->pdf_rev = 0.0f;
    float3 d;
    if (h.type == LIGHT_POINT || h.type == LIGHT_SPOT) {
        float4 pc, dc;   // position, cos_outer; axis, cos_inner (at the time)
        float3 Le;
        bdpt_point_state(sd, light, &h, time, &pc, &dc, &Le);
        y0->beta = Le;
        y0->p = pc.xyz;
        y0->ng = y0->ns = (float3)(0.0f, 0.0f, 1.0f);
        y0->on_surface = 0;
        y0->pdf_fwd = h.pmf;   // the position is a delta: only the choice counts
        if (h.type == LIGHT_POINT) {
            d = square_to_uniform_sphere(u_dir);
            *pdf_dir = INV_4PI_F;
        } else {
            float3 t, b;
            onb_from_normal(dc.xyz, &t, &b);
            float3 w = square_to_uniform_cone(u_dir, pc.w);
            d = to_world(w, t, b, dc.xyz);
            *pdf_dir = 1.0f / (TWO_PI_F * (1.0f - pc.w));
            Le *= spot_falloff(w.z, pc.w, dc.w);
        }
        *beta = Le / (h.pmf * *pdf_dir);
        ray->o = y0->p;
    } else if (LIGHT_IS_AREA(h.type)) {
        float3 p, n;
        light_area_point(sd, light, &h, u_pos, time, &p, &n);
        y0->p = p;
        y0->ng = y0->ns = n;
        y0->on_surface = 1;
        y0->pdf_fwd = h.pmf / bdpt_light_area(sd, light, &h, time);
        float3 side = n;
        float sides = 1.0f;
        if (h.flags & PRIM_FLAG_EMIT_TWO_SIDED) {
            sides = 2.0f;
            if (u_dir.x < 0.5f) { side = -n; u_dir.x = 2.0f * u_dir.x; } else { u_dir.x = 2.0f * u_dir.x - 1.0f; }
        }
        float3 t, b;
        onb_from_normal(side, &t, &b);
        float3 w = square_to_cosine_hemisphere(u_dir);
        if (!(w.z > 0.0f)) return 0;
        d = to_world(w, t, b, side);
        *pdf_dir = w.z * INV_PI_F / sides;
        *beta = h.Le * (w.z / (y0->pdf_fwd * *pdf_dir));
        ray->o = offset_origin(p, n, d);
    } else {
        return 0;   // infinite lights: refused by the contract
    }
    ray->d = d;
    ray->tmax = RAY_TMAX_F;
    return all(isfinite(*beta)) && *pdf_dir > 0.0f;
}

// A BSDF-sampled walk from path[0] along `ray`: fills path[1..] (at most max_vertices in
// all) and returns the vertex count. importance: a light subpath (adjoint BSDFs).
inline int random_walk(const SceneGeometry* geo, SceneData* sd, Ray ray, float3 beta, float pdf_dir, PathVertex* path,
                       int max_vertices, int importance, Sampler* smp, uint dim0, float time) {
    int n = 1;
    float pdf_fwd = pdf_dir;
    while (n < max_vertices) {
        Hit hit;
        if (!bvh_closest_at(geo->nodes, geo->prims, geo->root, ray.o, ray.d, ray.tmax, time, &hit)) break;
        Surface s = surface_at(sd, &ray, &hit);
#ifdef SCENE_MOTION
        surface_at_time(sd, &s, hit.prim, time);  // a moving triangle's normals at the time
#endif
        PathVertex* v = &path[n];
        PathVertex* prev = &path[n - 1];
        v->kind = VERTEX_SURFACE;
        v->p = s.p;
        v->ng = s.ng;
        v->ns = s.ns;
        v->beta = beta;
        v->on_surface = 1;
        v->light = s.light;
        v->emission = s.emission;
        v->flags = s.flags;
        v->m = material_load(sd->materials, s.material);
        material_apply_texture(sd, &v->m, &s, 0.0f, ray.d);   // the finest texture level
        v->delta = material_is_delta(&v->m);
        v->pdf_fwd = convert_density(prev, pdf_fwd, v);
        v->pdf_rev = 0.0f;
        ++n;
        if (n >= max_vertices) break;

        float3 wo = -ray.d;
        Material m;
        float3 ng, ns, tt, tb;
        if (!vertex_frame(v, wo, &m, &ng, &ns, &tt, &tb)) break;
        int front = dot(s.ng, wo) > 0.0f;
        float eta_rel = (v->m.type == MAT_DIELECTRIC) ? (front ? v->m.p0 : 1.0f / v->m.p0) : 1.0f;
        float3 wo_l = to_local(wo, tt, tb, ns);
        smp->dim = dim0 + 4u * (uint)(n - 2);
        float4 u1 = sampler_next_4x1d(smp);
        float2 u2 = sampler_next_2d(smp);
        BsdfSample bs;
        if (!bsdf_sample(&m, wo_l, u1.y, u2, eta_rel, &bs)) break;
        float3 wi = to_world(bs.wi, tt, tb, ns);
        int refracted = bs.wi.z < 0.0f;
        if ((dot(wi, ng) > 0.0f) == refracted) break;
        float3 w = bs.weight;
        if (importance) w *= (bs.eta * bs.eta) * shading_correction(wo, wi, ns, ng);   // importance is not scaled by 1/eta^2
        beta *= w;
        float pdf_rev = 0.0f;
        if (v->delta) {
            pdf_fwd = 0.0f;
        } else {
            pdf_fwd = bs.pdf;
            pdf_rev = bsdf_pdf(&m, bs.wi, wo_l);
        }
        prev->pdf_rev = convert_density(v, pdf_rev, prev);
        if (!(max3(beta) > 0.0f) || !all(isfinite(beta))) break;
        ray.o = offset_origin(s.p, ng, wi);
        ray.d = wi;
        ray.tmax = RAY_TMAX_F;
    }
    return n;
}

// Whether the segment between points a (normal na) and b (normal nb; 0: a point) is unblocked at `time`.
inline int segment_visible(const SceneGeometry* geo, float3 a, float3 na, float3 b, float3 nb, float time) {
    float3 w = b - a;
    Ray r;
    r.o = offset_origin(a, na, w);
    float3 target = dot(nb, nb) > 0.0f ? offset_origin(b, nb, -w) : b;
    r.d = target - r.o;
    r.tmax = 1.0f - 1.0e-4f;
    return !bvh_occluded_at(geo->nodes, geo->prims, geo->root, r.o, r.d, r.tmax, time);
}

// The MIS weight (power heuristic) of strategy (s, t); `sampled`: the vertex that replaces
// y_0 (s = 1) or z_0 (t = 1). pbrt-v3's MISWeight, on copies of the densities.
inline float mis_weight(const SceneData* sd, const Camera* cam, const PathVertex* camera, const PathVertex* light,
                        const PathVertex* sampled, int s, int t, float time) {
    if (s + t == 2) return 1.0f;
    float cf[BDPT_CAMERA_VERTICES], cr[BDPT_CAMERA_VERTICES];
    int cd[BDPT_CAMERA_VERTICES];
    float lfw[BDPT_LIGHT_VERTICES], lr[BDPT_LIGHT_VERTICES];
    int ld[BDPT_LIGHT_VERTICES];
    for (int i = 0; i < t; ++i) { cf[i] = camera[i].pdf_fwd; cr[i] = camera[i].pdf_rev; cd[i] = camera[i].delta; }
    for (int i = 0; i < s; ++i) { lfw[i] = light[i].pdf_fwd; lr[i] = light[i].pdf_rev; ld[i] = light[i].delta; }
    const PathVertex* qs = s > 0 ? (s == 1 ? sampled : &light[s - 1]) : 0;
    const PathVertex* pt = t > 0 ? (t == 1 ? sampled : &camera[t - 1]) : 0;
    const PathVertex* qs_minus = s > 1 ? &light[s - 2] : 0;
    const PathVertex* pt_minus = t > 1 ? &camera[t - 2] : 0;
    if (s == 1) { lfw[0] = sampled->pdf_fwd; lr[0] = 0.0f; ld[0] = 0; }
    if (t == 1) { cf[0] = sampled->pdf_fwd; cr[0] = 0.0f; cd[0] = 0; }
    // The connection's ends are connectible: not delta for this strategy.
    if (pt) cd[t - 1] = 0;
    if (qs) ld[s - 1] = 0;
    if (pt) cr[t - 1] = s > 0 ? vertex_pdf(sd, cam, qs, qs_minus, pt, time) : light_origin_pdf(sd, pt, time);
    if (pt_minus) cr[t - 2] = s > 0 ? vertex_pdf(sd, cam, pt, qs, pt_minus, time) : light_pdf_area(sd, pt, pt_minus, time);
    if (qs) lr[s - 1] = vertex_pdf(sd, cam, pt, pt_minus, qs, time);
    if (qs_minus) lr[s - 2] = vertex_pdf(sd, cam, qs, pt, qs_minus, time);
    float sum = 0.0f, ri = 1.0f;
    for (int i = t - 1; i > 0; --i) {
        ri *= remap0(cr[i]) / remap0(cf[i]);
        if (!cd[i] && !cd[i - 1]) sum += ri * ri;
    }
    ri = 1.0f;
    int delta_light = s > 0 ? light_is_delta(sd, s == 1 ? sampled->light : light[0].light) : 0;
    for (int i = s - 1; i >= 0; --i) {
        ri *= remap0(lr[i]) / remap0(lfw[i]);
        int delta_before = i > 0 ? ld[i - 1] : delta_light;
        if (!ld[i] && !delta_before) sum += ri * ri;
    }
    return 1.0f / (1.0f + sum);
}

// Next-event estimation at camera vertex pt (from prev): a light point, its vertex in
// *lv; returns the unoccluded contribution before the camera throughput.
inline float3 connect_to_light(const SceneGeometry* geo, const SceneData* sd, const PathVertex* pt, const PathVertex* prev,
                               float u_sel, float2 u, float time, PathVertex* lv) {
    if (sd->n_lights == 0 || pt->delta) return (float3)(0.0f);
    int light = light_select(sd, u_sel);
    LightHead h = light_head(sd, light);
    if (!(h.pmf > 0.0f)) return (float3)(0.0f);
    lv->kind = VERTEX_LIGHT;
    lv->delta = 0;
    lv->light = light;
    lv->emission = -1;
    lv->flags = h.flags;
    lv->pdf_rev = 0.0f;
    lv->beta = (float3)(0.0f);
    float3 Le = h.Le;
    float conv;   // |cos at the light| / (d^2 pmf p_A): the solid-angle density's inverse
    float3 wi;
    if (h.type == LIGHT_POINT || h.type == LIGHT_SPOT) {
        float4 pc, dc;   // at the time
        bdpt_point_state(sd, light, &h, time, &pc, &dc, &Le);
        lv->p = pc.xyz;
        lv->ng = lv->ns = (float3)(0.0f);
        lv->on_surface = 0;
        lv->pdf_fwd = h.pmf;
        float3 w = lv->p - pt->p;
        float d2 = dot(w, w);
        if (!(d2 > 0.0f)) return (float3)(0.0f);
        wi = w * rsqrt(d2);
        if (h.type == LIGHT_SPOT) Le *= spot_falloff(-dot(dc.xyz, wi), pc.w, dc.w);
        conv = 1.0f / (d2 * h.pmf);
    } else if (LIGHT_IS_AREA(h.type)) {
        float3 p, n;
        light_area_point(sd, light, &h, u, time, &p, &n);
        lv->p = p;
        lv->ng = lv->ns = n;
        lv->on_surface = 1;
        lv->pdf_fwd = h.pmf / bdpt_light_area(sd, light, &h, time);
        float3 w = p - pt->p;
        float d2 = dot(w, w);
        if (!(d2 > 0.0f)) return (float3)(0.0f);
        wi = w * rsqrt(d2);
        float cl = -dot(n, wi);
        if (!(h.flags & PRIM_FLAG_EMIT_TWO_SIDED) && cl <= 0.0f) return (float3)(0.0f);
        conv = fabs(cl) / (d2 * lv->pdf_fwd);
    } else {
        return (float3)(0.0f);
    }
    float3 wo = normalize(prev->p - pt->p);
    float3 f = vertex_eval(pt, wo, wi, 0);
    float3 c = f * Le * conv;
    if (!(max3(c) > 0.0f)) return (float3)(0.0f);
    if (!segment_visible(geo, pt->p, pt->ng, lv->p, lv->ng, time)) return (float3)(0.0f);
    return c;
}

__kernel void bdpt_trace(
    GEOMETRY_PARAMS,
    SCENE_DATA_PARAMS,
    CAMERA_TILE_PARAMS,
    uint seed, int max_depth, int strategy_s, int strategy_t,
    SAMPLE_PARAMS,
    __global float4* restrict out_splat,       // [item * BDPT_MAX_DEPTH + k]: rgb of light tracing, w = 1 if any
    __global float2* restrict out_splat_film)  // its film position (pixels)
{
    int gid = get_global_id(0);
    if (gid >= tile_w * tile_h * n_samples) return;
    const SceneGeometry geo = scene_geometry(GEOMETRY_PARAMS_ARGS);
    SceneData sd = scene_data(SCENE_DATA_PARAMS_ARGS);
    Camera cam = CAMERA_OF_PARAMS();
    // bdpt does not clip at the near plane: its light paths connect to the lens itself, so a clipped
    // primary ray would disagree with them about what lies in front of the plane
    cam.near_clip = 0.0f;
    const CameraMotion cam_motion = CAMERA_MOTION_OF_PARAMS();
    Sampler smp;
    float2 film;
    Ray ray = camera_path_ray(&cam, gid, tile_x0, tile_y0, tile_w, tile_h, sample0, film_w, seed, 0u, 1, &smp, &film);
    // the sample's time over the shutter (a number of its own key, as the path integrator draws it)
    const float time = uint_to_unit_float(sampler_hash(&smp, BDPT_TIME_DIM, 13u));
    if (cam_motion.keys > 0) {  // the camera at the sample's time: its primary ray as the path tracer's, its pinhole
        ray.d = camera_primary_at(&cam, &cam_motion, film, time, &smp, &ray.o);
        cam = bdpt_camera_at(&cam, &cam_motion, time);
    }
    for (int k = 0; k < BDPT_MAX_DEPTH; ++k) {
        out_splat[gid * BDPT_MAX_DEPTH + k] = (float4)(0.0f);
        out_splat_film[gid * BDPT_MAX_DEPTH + k] = (float2)(0.0f);
    }

    PathVertex camera[BDPT_CAMERA_VERTICES];
    PathVertex light[BDPT_LIGHT_VERTICES];
    camera[0].kind = VERTEX_CAMERA;
    camera[0].p = cam.origin;
    camera[0].ng = camera[0].ns = normalize(cam.forward);
    camera[0].beta = (float3)(1.0f);
    camera[0].pdf_fwd = 1.0f;
    camera[0].pdf_rev = 0.0f;
    camera[0].delta = 0;
    camera[0].on_surface = 0;
    camera[0].light = camera[0].emission = -1;
    camera[0].flags = 0;
    int depth_cap = min(max_depth, BDPT_MAX_DEPTH);
    int nc = random_walk(&geo, &sd, ray, (float3)(1.0f), camera_pdf_dir(&cam, ray.d), camera, depth_cap + 1, 0, &smp,
                         BDPT_CAMERA_DIM, time);

    int nl = 0;
    smp.dim = BDPT_LIGHT_START_DIM;
    float4 ul = sampler_next_4x1d(&smp);
    float2 u_pos = sampler_next_2d(&smp);
    float2 u_dir = sampler_next_2d(&smp);
    Ray lray;
    float3 lbeta;
    float lpdf;
    if (light_subpath_start(&sd, ul.x, u_pos, u_dir, time, &light[0], &lray, &lbeta, &lpdf))
        nl = random_walk(&geo, &sd, lray, lbeta, lpdf, light, depth_cap, 1, &smp, BDPT_LIGHT_DIM, time);

    float3 L = (float3)(0.0f);
    float coverage = nc > 1 ? 1.0f : 0.0f;
    float4 aov0 = (float4)(0.0f), aov1 = (float4)(0.0f);
    if (nc > 1) {
        aov0 = (float4)(dot(camera[1].p - cam.origin, normalize(cam.forward)), camera[1].ns);
        aov1 = (float4)(material_albedo(&camera[1].m), 1.0f);
    }
    const float film_area = camera_film_area(&cam);
    const float3 cam_axis = normalize(cam.forward);
    for (int t = 1; t <= nc; ++t) {
        for (int s = 0; s <= nl; ++s) {
            int segments = s + t - 1;
            if ((s == 1 && t == 1) || segments < 1 || segments > max_depth) continue;
            if (strategy_s >= 0 && (s != strategy_s || t != strategy_t)) continue;
            PathVertex sampled;
            float3 c = (float3)(0.0f);
            if (s == 0) {
                const PathVertex* pt = &camera[t - 1];
                if (pt->kind != VERTEX_SURFACE || pt->emission < 0) continue;
                Surface es;
                es.ng = pt->ng;
                es.emission = pt->emission;
                es.flags = pt->flags;
                c = pt->beta * surface_emission(&sd, &es, normalize(camera[t - 2].p - pt->p));
            } else if (t == 1) {
                const PathVertex* qs = &light[s - 1];
                if (qs->kind != VERTEX_SURFACE || qs->delta) continue;
                float3 w = cam.origin - qs->p;
                float d2 = dot(w, w);
                if (!(d2 > 0.0f)) continue;
                float3 wn = w * rsqrt(d2);
                float2 fpos;
                if (!camera_raster(&cam, -wn, &fpos)) continue;
                float cos_c = dot(-wn, cam_axis);
                // We = 1 / (A cos^4) over the pinhole's density d^2 / cos: We cos / d^2
                float we = 1.0f / (film_area * cos_c * cos_c * cos_c * d2);
                float3 f = vertex_eval(qs, normalize(light[s - 2].p - qs->p), wn, 1);
                c = qs->beta * f * we;
                if (!(max3(c) > 0.0f) || !segment_visible(&geo, qs->p, qs->ng, cam.origin, (float3)(0.0f), time)) continue;
                sampled = camera[0];
                sampled.pdf_fwd = 1.0f;
                float w_mis = strategy_s >= 0 ? 1.0f : mis_weight(&sd, &cam, camera, light, &sampled, s, t, time);
                c *= w_mis;
                if (all(isfinite(c))) {
                    out_splat[gid * BDPT_MAX_DEPTH + (s - 2)] = (float4)(c, 1.0f);
                    out_splat_film[gid * BDPT_MAX_DEPTH + (s - 2)] = fpos;
                }
                continue;
            } else if (s == 1) {
                const PathVertex* pt = &camera[t - 1];
                if (pt->kind != VERTEX_SURFACE) continue;
                smp.dim = BDPT_NEE_DIM + 4u * (uint)t;
                float4 un = sampler_next_4x1d(&smp);
                float2 u2 = sampler_next_2d(&smp);
                c = pt->beta * connect_to_light(&geo, &sd, pt, &camera[t - 2], un.x, u2, time, &sampled);
            } else {
                const PathVertex* qs = &light[s - 1];
                const PathVertex* pt = &camera[t - 1];
                if (qs->kind != VERTEX_SURFACE || pt->kind != VERTEX_SURFACE || qs->delta || pt->delta) continue;
                float3 w = pt->p - qs->p;
                float d2 = dot(w, w);
                if (!(d2 > 0.0f)) continue;
                float3 wn = w * rsqrt(d2);
                float3 fq = vertex_eval(qs, normalize(light[s - 2].p - qs->p), wn, 1);
                float3 fp = vertex_eval(pt, normalize(camera[t - 2].p - pt->p), -wn, 0);
                c = qs->beta * fq * fp * pt->beta / d2;
                if (!(max3(c) > 0.0f) || !segment_visible(&geo, qs->p, qs->ng, pt->p, pt->ng, time)) continue;
            }
            if (!(max3(c) > 0.0f)) continue;
            float w_mis = strategy_s >= 0 ? 1.0f : mis_weight(&sd, &cam, camera, light, &sampled, s, t, time);
            L += c * w_mis;
        }
    }
    if (!all(isfinite(L))) L = (float3)(0.0f);
    out_radiance[gid] = (float4)(L, coverage);
    out_film[gid] = film;
    out_aov0[gid] = aov0;
    out_aov1[gid] = aov1;
}
