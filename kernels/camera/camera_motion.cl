// A camera that moves while the shutter is open (motion blur; host side:
// worker/motion_blur.py camera_motion, the camera's tracks evaluated at K times
// over the shutter).
//
// The host gives the camera's look-at inputs at K evenly spaced times u_i = i / (K - 1)
// over the shutter (its keys: the eye, the target, the up hint; the vertical half-angle
// of the field of view, or an orthographic film's half height; a thin lens's aperture
// radius and focus distance; a shift lens's film shift), K = 2 for a camera that moves on straight lines, more
// for one that turns or follows a curved track (worker/motion_blur.py camera_steps).
// A sample at time u in [0, 1) takes each input linearly between the two keys around
// u (a direct index: the keys are evenly spaced) and rebuilds the look-at frame from
// them as a still does (service/scene/camera.py Camera.basis: g = normalize(target -
// eye), right = normalize(g x up), up = right x g). So a linear camera track is
// followed exactly; a turn or a curve by K - 1 chords of the look-at inputs (the
// gaze's lerp, renormalised), not a slerp. With K = 2 the key index is 0 and the
// fraction is u itself: the two-step camera's arithmetic, bit for bit.
// Lane-generic (core/lanes.cl): every lane has its own time.
#ifndef CAMERA_CAMERA_MOTION_CL
#define CAMERA_CAMERA_MOTION_CL

#include "camera/camera.cl"

// CAMERA_MOTION_KEY_ROWS float4 rows per key in cam_keys: eye (w: view, the half-angle or half
// height), target (w: aperture radius), up hint (w: focus distance), the film's shift (xy: screen units,
// as Camera's shift_x, shift_y: camera/pinhole.cl)
#define CAMERA_MOTION_KEY_ROWS 4

typedef struct {
    int keys;                          // K >= 2 (0: the camera holds still; the rows are unused)
    __global const float4* rows;       // CAMERA_MOTION_KEY_ROWS per key, in time order
} CameraMotion;

// The CameraMotion of a kernel's CAMERA_PARAMS.
#define CAMERA_MOTION_OF_PARAMS() {cam_moving, cam_keys}

// a + (b - a) f, per lane (the two-step camera's lerp of uniform ends, on gathered keys)
inline lv3 camera_motion_lerp3(lv4 a, lv4 b, lf f) {
    return v3_madd(v4_xyz(a), v3_sub(v4_xyz(b), v4_xyz(a)), f);
}

inline lf camera_motion_lerp1(lf a, lf b, lf f) {
    return a + (b - a) * f;
}

// The primary ray of film position `film` (pixels) at time u over the shutter: *o its
// origin, the unit direction returned. c gives the type and the film (inv_w, inv_h);
// smp the lens sample (the same as camera_primary's: camera_lens_sample).
inline lv3 camera_primary_at(const Camera* c, const CameraMotion* m, lv2 film, lf u, const Sampler* smp, lv3* o) {
    const int segs = m->keys - 1;
    const lf x = u * (float)segs;
    li j = lf_to_li(x);  // x >= 0: the integer part
    j = j > segs - 1 ? LI(segs - 1) : j;
    j = j < 0 ? LI(0) : j;
    const lf f = x - li_to_lf(j);
    const li r0 = CAMERA_MOTION_KEY_ROWS * j, r1 = r0 + CAMERA_MOTION_KEY_ROWS;
    const lv4 eye0 = gather_f4(m->rows, r0), eye1 = gather_f4(m->rows, r1);
    const lv4 target0 = gather_f4(m->rows, r0 + 1), target1 = gather_f4(m->rows, r1 + 1);
    const lv4 hint0 = gather_f4(m->rows, r0 + 2), hint1 = gather_f4(m->rows, r1 + 2);
    const lv3 eye = camera_motion_lerp3(eye0, eye1, f);
    const lv3 target = camera_motion_lerp3(target0, target1, f);
    const lv3 hint = camera_motion_lerp3(hint0, hint1, f);
    const lv3 g = v3_normalize(v3_sub(target, eye));
    const lv3 right = v3_normalize(v3_cross(g, hint));
    const lv3 up = v3_cross(right, g);
    const lf view = camera_motion_lerp1(eye0.w, eye1.w, f);
    const lf sy = c->type == CAMERA_ORTHOGRAPHIC ? view : tan(view);
    const lf sx = sy * (c->inv_h / c->inv_w);
    // a shift lens's film shift, between the keys as the rest (0 for an orthographic camera: camera/pinhole.cl)
    const lv4 shift0 = gather_f4(m->rows, r0 + 3), shift1 = gather_f4(m->rows, r1 + 3);
    const lf fx = 2.0f * film.x * c->inv_w - 1.0f + camera_motion_lerp1(shift0.x, shift1.x, f);
    const lf fy = 1.0f - 2.0f * film.y * c->inv_h + camera_motion_lerp1(shift0.y, shift1.y, f);
    if (c->type == CAMERA_ORTHOGRAPHIC) {
        *o = camera_clip_near(v3_add(v3_add(eye, v3_scale(right, sx * fx)), v3_scale(up, sy * fy)), g, g, c->near_clip);
        return g;
    }
    const lv3 d = v3_normalize(v3_add(v3_add(g, v3_scale(right, sx * fx)), v3_scale(up, sy * fy)));
    *o = eye;
    // a lens where either key around the lane's time has an aperture (a pinhole between keys without: its ray)
    const li lens_on = (target0.w > 0.0f) | (target1.w > 0.0f);
    if (c->type == CAMERA_THIN_LENS && lany(lens_on)) {
        const lf aperture = camera_motion_lerp1(target0.w, target1.w, f);
        const lf focus_distance = camera_motion_lerp1(hint0.w, hint1.w, f);
        const lv3 focus = v3_madd(eye, d, focus_distance / v3_dot(d, g));
        const lv2 disk = square_to_disk_concentric(camera_lens_sample(smp));
        const lv3 lens = v3_add(eye, v3_add(v3_scale(right, disk.x * aperture), v3_scale(up, disk.y * aperture)));
        const lv3 dl = v3_sel(lens_on, v3_normalize(v3_sub(focus, lens)), d);
        *o = camera_clip_near(v3_sel(lens_on, lens, eye), dl, g, c->near_clip);
        return dl;
    }
    *o = camera_clip_near(eye, d, g, c->near_clip);
    return d;
}

#endif
