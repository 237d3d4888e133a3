// A camera that moves while the shutter is open (motion blur; host side:
// worker/scene_compile.py camera_vectors, the scene evaluated at the shutter's
// open and close by service/scene/timeline.py scene_at_time).
//
// The host gives the camera's look-at inputs at both ends (the eye, the target,
// the up hint; the vertical half-angle of the field of view, or an orthographic
// film's half height; a thin lens's aperture radius and focus distance). A sample
// at time u in [0, 1) over the shutter takes each of them linearly between the ends
// and rebuilds the look-at frame from them as a still does (service/scene/camera.py
// Camera.basis: g = normalize(target - eye), right = normalize(g x up), up = right x g).
// So a linear camera track is followed exactly; a rotation is the chord of the
// look-at frame (the gaze's lerp, renormalised), not a slerp; a cubic track is
// followed by its chord over the shutter, like the moving spheres.
// Lane-generic (core/lanes.cl): every lane has its own time.
#ifndef CAMERA_CAMERA_MOTION_CL
#define CAMERA_CAMERA_MOTION_CL

#include "camera/camera.cl"

typedef struct {
    float4 eye0, target0, uphint0;  // the shutter's open; w: view (half-angle or half height), aperture, focus
    float4 eye1, target1, uphint1;  // its close
} CameraMotion;

// The CameraMotion of a kernel's CAMERA_PARAMS.
#define CAMERA_MOTION_OF_PARAMS() {cam_eye0, cam_target0, cam_uphint0, cam_eye1, cam_target1, cam_uphint1}

inline lv3 camera_motion_lerp3(float4 a, float4 b, lf u) {
    return v3_madd(v3_uni(a.xyz), v3_uni(b.xyz - a.xyz), u);
}

inline lf camera_motion_lerp1(float a, float b, lf u) {
    return LF(a) + LF(b - a) * u;
}

// The primary ray of film position `film` (pixels) at time u over the shutter: *o its
// origin, the unit direction returned. c gives the type and the film (inv_w, inv_h);
// smp the lens sample (the same as camera_primary's: camera_lens_sample).
inline lv3 camera_primary_at(const Camera* c, const CameraMotion* m, lv2 film, lf u, const Sampler* smp, lv3* o) {
    const lv3 eye = camera_motion_lerp3(m->eye0, m->eye1, u);
    const lv3 target = camera_motion_lerp3(m->target0, m->target1, u);
    const lv3 hint = camera_motion_lerp3(m->uphint0, m->uphint1, u);
    const lv3 g = v3_normalize(v3_sub(target, eye));
    const lv3 right = v3_normalize(v3_cross(g, hint));
    const lv3 up = v3_cross(right, g);
    const lf view = camera_motion_lerp1(m->eye0.w, m->eye1.w, u);
    const lf sy = c->type == CAMERA_ORTHOGRAPHIC ? view : tan(view);
    const lf sx = sy * (c->inv_h / c->inv_w);
    const lf fx = 2.0f * film.x * c->inv_w - 1.0f;
    const lf fy = 1.0f - 2.0f * film.y * c->inv_h;
    if (c->type == CAMERA_ORTHOGRAPHIC) {
        *o = v3_add(v3_add(eye, v3_scale(right, sx * fx)), v3_scale(up, sy * fy));
        return g;
    }
    const lv3 d = v3_normalize(v3_add(v3_add(g, v3_scale(right, sx * fx)), v3_scale(up, sy * fy)));
    const lf aperture = camera_motion_lerp1(m->target0.w, m->target1.w, u);
    if (c->type == CAMERA_THIN_LENS && (m->target0.w > 0.0f || m->target1.w > 0.0f)) {
        const lf focus_distance = camera_motion_lerp1(m->uphint0.w, m->uphint1.w, u);
        const lv3 focus = v3_madd(eye, d, focus_distance / v3_dot(d, g));
        const lv2 disk = square_to_disk_concentric(camera_lens_sample(smp));
        const lv3 lens = v3_add(eye, v3_add(v3_scale(right, disk.x * aperture), v3_scale(up, disk.y * aperture)));
        *o = lens;
        return v3_normalize(v3_sub(focus, lens));
    }
    *o = eye;
    return d;
}

#endif
