// The thin-lens camera: depth of field (pbrt-v4 section 5.2.3 "The Thin Lens
// Model and Depth of Field"; Mitsuba 3's thinlens; Potmesil & Chakravarty 1981).
//
// The frame is the pinhole's (camera/pinhole.cl): right and up pre-scaled by
// aspect tan(fov/2) and tan(fov/2), forward unit, film y downward. The lens is a
// disk of radius aperture_radius around the origin, in the plane spanned by the
// unit right and up axes; the plane of focus lies focus_distance along forward.
// The primary ray for film position `film` and lens sample u:
//   the pinhole ray through film meets the plane of focus at
//     p_focus = origin + d_pinhole focus_distance / (d_pinhole . forward),
//   the ray starts at the lens point origin + aperture_radius (x right^ + y up^),
//     (x, y) = square_to_disk_concentric(u),
//   and points at p_focus.
// So every ray of one film position meets at p_focus (sharp), and a point at
// depth z is spread over a circle of angular diameter
//   2 aperture_radius |z - focus_distance| / (z focus_distance)
// on the film (the thin-lens circle of confusion divided by the film distance).
// aperture_radius = 0 is the pinhole.
// Lane-generic (core/lanes.cl).
#ifndef CAMERA_THIN_LENS_CL
#define CAMERA_THIN_LENS_CL

#include "camera/pinhole.cl"
#include "sampling/warp.cl"

typedef struct {
    Camera pin;            // the pinhole frame and film
    float3 lens_x, lens_y; // unit right and up: the lens plane's axes
    float aperture_radius;
    float focus_distance;
} ThinLensCamera;

inline ThinLensCamera thin_lens_make(float4 origin, float4 right, float4 up, float4 forward, int w, int h,
                                     float aperture_radius, float focus_distance) {
    ThinLensCamera c;
    c.pin = camera_make(origin, right, up, forward, w, h);
    c.lens_x = normalize(right.xyz);
    c.lens_y = normalize(up.xyz);
    c.aperture_radius = aperture_radius;
    c.focus_distance = focus_distance;
    return c;
}

// The primary ray of film position `film` (pixels) and lens sample u in [0,1)^2:
// *o its origin on the lens, the unit direction returned.
inline lv3 thin_lens_ray(const ThinLensCamera* c, lv2 film, lv2 u, lv3* o) {
    lv3 d = camera_direction(&c->pin, film);
    lv3 fwd = v3_uni(c->pin.forward);
    lv3 origin = v3_uni(c->pin.origin);
    lv3 focus = v3_madd(origin, d, c->focus_distance / v3_dot(d, fwd));
    lv2 disk = square_to_disk_concentric(u);
    lf lx = disk.x * c->aperture_radius, ly = disk.y * c->aperture_radius;
    lv3 lens = v3_add(origin, v3_add(v3_scale(v3_uni(c->lens_x), lx), v3_scale(v3_uni(c->lens_y), ly)));
    *o = lens;
    return v3_normalize(v3_sub(focus, lens));
}

#endif
