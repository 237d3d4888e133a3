// The pinhole camera of the scene's look-at frame.
//
// right and up arrive pre-scaled by aspect * tan(fov/2) and tan(fov/2), so a
// film position (fx, fy) in pixels maps to the direction
//   forward + (2 fx / W - 1) * right + (1 - 2 fy / H) * up
// (film y grows downward: row 0 is the top of the image).
#ifndef CAMERA_PINHOLE_CL
#define CAMERA_PINHOLE_CL

#include "core/ray.cl"

typedef struct {
    float3 origin;
    float3 right;
    float3 up;
    float3 forward;
    float inv_w;
    float inv_h;
} Camera;

inline Camera camera_make(float4 origin, float4 right, float4 up, float4 forward, int w, int h) {
    Camera c;
    c.origin = origin.xyz; c.right = right.xyz; c.up = up.xyz; c.forward = forward.xyz;
    c.inv_w = 1.0f / (float)w; c.inv_h = 1.0f / (float)h;
    return c;
}

inline Ray camera_ray(const Camera* c, float2 film) {
    float sx = 2.0f * film.x * c->inv_w - 1.0f;
    float sy = 1.0f - 2.0f * film.y * c->inv_h;
    Ray r;
    r.o = c->origin;
    r.d = normalize(c->forward + sx * c->right + sy * c->up);
    r.tmax = RAY_TMAX_F;
    return r;
}

#endif
