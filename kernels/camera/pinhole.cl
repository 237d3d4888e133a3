// The pinhole camera of the scene's look-at frame (the frame every camera type
// shares: camera/camera.cl starts the camera paths of a tile pass).
//
// right and up arrive pre-scaled by aspect * tan(fov/2) and tan(fov/2), so a
// film position (fx, fy) in pixels maps to the direction
//   forward + (2 fx / W - 1 + shift_x) * right + (1 - 2 fy / H + shift_y) * up
// (film y grows downward: row 0 is the top of the image; shift_x, shift_y: a shift
// lens's off-axis film, service/scene/camera.py Camera.shift, 0 without one).
// Lane-generic (core/lanes.cl): one ray or a packet's.
#ifndef CAMERA_PINHOLE_CL
#define CAMERA_PINHOLE_CL

#include "core/ray.cl"
#include "core/lanes.cl"

typedef struct {
    float3 origin;
    float3 right;
    float3 up;
    float3 forward;
    float inv_w;
    float inv_h;
    int type;                 // a CAMERA_* code (camera/camera.cl)
    float aperture_radius;    // thin lens
    float focus_distance;
    float near_clip;          // primary rays start on the plane near_clip along forward (camera/camera.cl)
    float shift_x, shift_y;   // the film's shift (a shift lens) in screen units: 2 x the scene's camera.shift
} Camera;

// The camera and tile-pass arguments that every integrator kernel takes after the
// scene's (host side: worker/integrators/*.py pass them in this order).
// CAMERA_TILE_PARAMS (the camera vectors, film size, tile and samples): kernels/layout/kernel_args.py.

inline Camera camera_make(float4 origin, float4 right, float4 up, float4 forward, int w, int h) {
    Camera c;
    c.origin = origin.xyz; c.right = right.xyz; c.up = up.xyz; c.forward = forward.xyz;
    c.inv_w = 1.0f / (float)w; c.inv_h = 1.0f / (float)h;
    c.type = CAMERA_PERSPECTIVE; c.aperture_radius = 0.0f; c.focus_distance = 1.0f; c.near_clip = 0.0f;
    c.shift_x = 0.0f; c.shift_y = 0.0f;
    return c;
}

// The unit direction of the primary ray through film position `film` (pixels); it starts at c->origin.
inline lv3 camera_direction(const Camera* c, lv2 film) {
    lf sx = 2.0f * film.x * c->inv_w - 1.0f + c->shift_x;
    lf sy = 1.0f - 2.0f * film.y * c->inv_h + c->shift_y;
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


#endif
