// The orthographic camera: the parallel (orthographic) projection. Every primary ray
// points along forward; its origin is the film position's point of a film
// rectangle of world-space size film_width x film_height, centred on the origin
// and spanned by the unit right and up axes (film y downward, as the pinhole's):
//   origin + (2 fx / W - 1) (film_width / 2) right^ + (1 - 2 fy / H) (film_height / 2) up^
// Lane-generic (core/lanes.cl).
#ifndef CAMERA_ORTHOGRAPHIC_CL
#define CAMERA_ORTHOGRAPHIC_CL

#include "core/lanes.cl"

typedef struct {
    float3 origin;
    float3 right;    // right^ film_width / 2
    float3 up;       // up^ film_height / 2
    float3 forward;  // unit
    float inv_w, inv_h;
} OrthoCamera;

// right, up, forward: the camera's axes (normalised here); w, h: the film in pixels.
inline OrthoCamera orthographic_make(float4 origin, float4 right, float4 up, float4 forward, int w, int h,
                                     float film_width, float film_height) {
    OrthoCamera c;
    c.origin = origin.xyz;
    c.right = normalize(right.xyz) * (0.5f * film_width);
    c.up = normalize(up.xyz) * (0.5f * film_height);
    c.forward = normalize(forward.xyz);
    c.inv_w = 1.0f / (float)w;
    c.inv_h = 1.0f / (float)h;
    return c;
}

// The primary ray of film position `film` (pixels): *o its origin, the (unit) direction returned.
inline lv3 orthographic_ray(const OrthoCamera* c, lv2 film, lv3* o) {
    lf sx = 2.0f * film.x * c->inv_w - 1.0f;
    lf sy = 1.0f - 2.0f * film.y * c->inv_h;
    *o = v3_add(v3_add(v3_uni(c->origin), v3_scale(v3_uni(c->right), sx)), v3_scale(v3_uni(c->up), sy));
    return v3_uni(c->forward);
}

#endif
