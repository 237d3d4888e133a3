// The pinhole camera of the scene's look-at frame, and the start of every
// camera path of a tile pass.
//
// right and up arrive pre-scaled by aspect * tan(fov/2) and tan(fov/2), so a
// film position (fx, fy) in pixels maps to the direction
//   forward + (2 fx / W - 1) * right + (1 - 2 fy / H) * up
// (film y grows downward: row 0 is the top of the image).
// Lane-generic (core/lanes.cl): one ray or a packet's.
#ifndef CAMERA_PINHOLE_CL
#define CAMERA_PINHOLE_CL

#include "core/ray.cl"
#include "core/lanes.cl"
#include "sampling/sobol_owen.cl"

typedef struct {
    float3 origin;
    float3 right;
    float3 up;
    float3 forward;
    float inv_w;
    float inv_h;
} Camera;

// The camera and tile-pass arguments that every integrator kernel takes after the
// scene's (host side: worker/integrators/*.py pass them in this order).
// CAMERA_TILE_PARAMS (the camera vectors, film size, tile and samples): kernels/layout/kernel_args.py.

inline Camera camera_make(float4 origin, float4 right, float4 up, float4 forward, int w, int h) {
    Camera c;
    c.origin = origin.xyz; c.right = right.xyz; c.up = up.xyz; c.forward = forward.xyz;
    c.inv_w = 1.0f / (float)w; c.inv_h = 1.0f / (float)h;
    return c;
}

// The unit direction of the primary ray through film position `film` (pixels); it starts at c->origin.
inline lv3 camera_direction(const Camera* c, lv2 film) {
    lf sx = 2.0f * film.x * c->inv_w - 1.0f;
    lf sy = 1.0f - 2.0f * film.y * c->inv_h;
    lv3 d = v3_add(v3_add(v3_uni(c->forward), v3_scale(v3_uni(c->right), sx)), v3_scale(v3_uni(c->up), sy));
    return v3_normalize(d);
}

#if LANES == 1
inline Ray camera_ray(const Camera* c, float2 film) {
    Ray r;
    r.o = c->origin;
    r.d = camera_direction(c, film);
    r.tmax = RAY_TMAX_F;
    return r;
}
#endif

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
// centre unless jitter). Returns the film position; *smp is the sampler after it.
inline lv2 camera_path_start(const Camera* cam, li item, int tile_x0, int tile_y0, int tile_w, int tile_h, int sample0,
                             int film_w, uint seed, uint kind, int jitter, Sampler* smp, lv3* dir) {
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
    *dir = camera_direction(cam, film);
    return film;
}

#if LANES == 1
// camera_path_start for one work item, as a Ray of the intersection core.
inline Ray camera_path_ray(const Camera* cam, int item, int tile_x0, int tile_y0, int tile_w, int tile_h, int sample0,
                           int film_w, uint seed, uint kind, int jitter, Sampler* smp, float2* film) {
    Ray r;
    *film = camera_path_start(cam, item, tile_x0, tile_y0, tile_w, tile_h, sample0, film_w, seed, kind, jitter, smp, &r.d);
    r.o = cam->origin;
    r.tmax = RAY_TMAX_F;
    return r;
}
#endif

#endif
