// The scene's camera, whichever its type, and the start of every camera path of
// a tile pass (every integrator's: the path tracer, the photon mapper's gather
// pass, the volume compositor).
//
// CAMERA_PARAMS (kernels/layout/kernel_args.py; host: worker/scene_compile.py:
// camera_vectors) carry the look-at frame, the type and the lens:
//   CAMERA_PERSPECTIVE   the pinhole (camera/pinhole.cl): right and up pre-scaled
//                        by aspect tan(fov_y/2) and tan(fov_y/2)
//   CAMERA_THIN_LENS     the pinhole's frame and a lens (camera/thin_lens.cl):
//                        cam_lens = (aperture radius, focus distance, near clip, 0)
//   CAMERA_ORTHOGRAPHIC  parallel rays (camera/orthographic.cl): right and up are
//                        the film's half extents in world units
// and cam_shift = (shift_x, shift_y, 0, 0), a perspective or thin lens's film shift in
// screen units (camera/pinhole.cl; 0 for an orthographic camera).
// Every type's primary ray starts on the near plane: the point of the ray from the
// lens (or film, orthographic) at depth near_clip along forward (cam_lens.z), as
// Mitsuba's sensors do (ray.o += d near_clip / d_z), so geometry nearer than that
// plane is cut away (camera_clip_near).
// The lens sample of a thin lens comes from its own sampler dimension
// (CAMERA_LENS_DIM, far past any path vertex's), a function of (seed, pixel,
// sample index) only: tiled and untiled renders agree, and the path's other
// dimensions are those of the pinhole's.
// Lane-generic (core/lanes.cl).
#ifndef CAMERA_CAMERA_CL
#define CAMERA_CAMERA_CL

#include "camera/pinhole.cl"
#include "camera/thin_lens.cl"
#include "camera/orthographic.cl"
#include "sampling/sobol_owen.cl"

#define CAMERA_LENS_DIM 0x7fff0000u

// The camera of a kernel's CAMERA_PARAMS: Camera cam = CAMERA_OF_PARAMS(); (a moving camera's
// keys, cam_moving and cam_keys, are camera/camera_motion.cl's)
#define CAMERA_OF_PARAMS() camera_of(cam_origin, cam_right, cam_up, cam_forward, film_w, film_h, cam_type, cam_lens, cam_shift)
inline Camera camera_of(float4 origin, float4 right, float4 up, float4 forward, int w, int h, int type, float4 lens,
                        float4 shift) {
    Camera c = camera_make(origin, right, up, forward, w, h);
    c.type = type;
    c.aperture_radius = lens.x;
    c.focus_distance = lens.y;
    c.near_clip = lens.z;
    c.shift_x = shift.x;
    c.shift_y = shift.y;
    return c;
}

// The origin o of a primary ray of unit direction d moved onto the near plane: near along the
// unit viewing direction fwd (Mitsuba: near_clip / d_z along d; d . fwd > 0 for every primary ray).
inline lv3 camera_clip_near(lv3 o, lv3 d, lv3 fwd, float near) {
    return near > 0.0f ? v3_madd(o, d, near / v3_dot(d, fwd)) : o;
}

inline lv2 camera_lens_sample(const Sampler* s) {
    const lu dim = LU(CAMERA_LENS_DIM);
    if (s->kind != 0u) return v2(sampler_independent(s, dim), sampler_independent(s, dim + 1u));
    return sobol_owen_2d(s->rindex, sampler_dim_seed(s, dim, 0x2c1b3c6du));
}

// The primary ray of film position `film` (pixels): *o its origin, the unit direction returned.
inline lv3 camera_primary(const Camera* c, lv2 film, const Sampler* smp, lv3* o) {
    if (c->type == CAMERA_ORTHOGRAPHIC) {
        OrthoCamera oc;
        oc.origin = c->origin; oc.right = c->right; oc.up = c->up; oc.forward = normalize(c->forward);
        oc.inv_w = c->inv_w; oc.inv_h = c->inv_h;
        lv3 d = orthographic_ray(&oc, film, o);
        *o = camera_clip_near(*o, d, v3_uni(oc.forward), c->near_clip);
        return d;
    }
    if (c->type == CAMERA_THIN_LENS && c->aperture_radius > 0.0f) {
        ThinLensCamera tl;
        tl.pin = *c;
        tl.lens_x = normalize(c->right);
        tl.lens_y = normalize(c->up);
        tl.aperture_radius = c->aperture_radius;
        tl.focus_distance = c->focus_distance;
        lv3 d = thin_lens_ray(&tl, film, camera_lens_sample(smp), o);
        *o = camera_clip_near(*o, d, v3_uni(c->forward), c->near_clip);
        return d;
    }
    lv3 d = camera_direction(c, film);
    *o = camera_clip_near(v3_uni(c->origin), d, v3_uni(c->forward), c->near_clip);
    return d;
}

// q = a / b for 0 <= a < 2^24 and b > 0 (the float quotient, corrected by one:
// SIMD units have no integer division).
inline li div_small(li a, int b, float inv_b) {
    li q = lf_to_li(li_to_lf(a) * inv_b);
    q = q * b > a ? q - 1 : q;
    q = (q + 1) * b <= a ? q + 1 : q;
    return q;
}

// The start of a camera path: work item `item` of a tile pass (items run
// sample-major, so consecutive items are neighbouring pixels at one sample
// index) has pixel (px, py) and sample index sample0 + item / tile_pixels; its
// sampler's dimensions 0-1 are the film position within the pixel (the pixel
// centre unless jitter). Returns the film position; *smp is the sampler after it,
// *org and *dir the primary ray.
inline lv2 camera_path_start(const Camera* cam, li item, int tile_x0, int tile_y0, int tile_w, int tile_h, int sample0,
                             int film_w, uint seed, uint kind, int jitter, Sampler* smp, lv3* org, lv3* dir) {
    int tile_pixels = tile_w * tile_h;
    li s_local = div_small(item, tile_pixels, 1.0f / (float)tile_pixels);
    li p_local = item - s_local * tile_pixels;
    li row = div_small(p_local, tile_w, 1.0f / (float)tile_w);
    li px = tile_x0 + (p_local - row * tile_w);
    li py = tile_y0 + row;
    *smp = sampler_start(seed, li_as_lu(py * film_w + px), li_as_lu(sample0 + s_local), kind);
    lv2 film = v2(li_to_lf(px), li_to_lf(py));
    if (jitter) {
        lv2 u = sampler_next_2d(smp);
        film.x += u.x;
        film.y += u.y;
    } else {
        film.x += 0.5f;
        film.y += 0.5f;
        smp->dim += 2u;
    }
    *dir = camera_primary(cam, film, smp, org);
    return film;
}

#if LANES == 1
// camera_path_start for one work item, as a Ray of the intersection core.
inline Ray camera_path_ray(const Camera* cam, int item, int tile_x0, int tile_y0, int tile_w, int tile_h, int sample0,
                           int film_w, uint seed, uint kind, int jitter, Sampler* smp, float2* film) {
    Ray r;
    *film = camera_path_start(cam, item, tile_x0, tile_y0, tile_w, tile_h, sample0, film_w, seed, kind, jitter, smp, &r.o, &r.d);
    r.tmax = RAY_TMAX_F;
    return r;
}
#endif

#endif
