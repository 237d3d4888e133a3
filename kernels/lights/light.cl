// Light sampling for next-event estimation, and the matching densities for MIS.
//
// A light is picked with the host's selection pmf (half by power, half even over the emitters:
// worker/scene_compile.py selection_weights; its alias table: one lookup, no search), then:
//   triangle emitter  uniform point on the triangle (pdf 1/A), converted to solid angle
//   disk emitter      uniform point on the disk (concentric map; pdf 1/A, A = pi |a x b|), converted
//   sphere emitter    uniform direction in the cone it subtends (pdf 1/(2 pi (1 - cos_max)));
//                     from inside the sphere, a uniform point on it
//   point light       its position (a delta light: no MIS)
//   spot light        its position, intensity times Mitsuba's falloff (delta)
//                     (a point, spot or directional light keyed over the shutter: its state at the sample's time)
//   directional       the direction against its travel; with an angular radius r, a
//                     uniform direction in the cone of half-angle r around it, of radiance
//                     E / (pi sin^2 r) over pdf 1 / (2 pi (1 - cos r)): counted as a delta
//                     light (weight 1, E 2 / (1 + cos r) per sample: E for r = 0), since no
//                     BSDF-sampled ray is ever said to reach it
//   environment       constant: a uniform direction on the sphere (pdf 1/(4 pi));
//                     an image: its luminance x sin theta distribution (lights/envmap.cl)
// All pdfs returned here are solid-angle densities times the selection pmf.
// Lane-generic (core/lanes.cl): each light type's code runs when any lane chose one.
#ifndef LIGHTS_LIGHT_CL
#define LIGHTS_LIGHT_CL

#include "scene/scene_data.cl"
#include "sampling/warp.cl"
#include "lights/envmap.cl"

// LIGHT_* types and the light record: kernels/layout/lights.py.

// Below sin^2(1.5 deg) the cone formulas lose precision in float: use the small-angle forms (as pbrt-v4).
#define SMALL_SIN2_F 0.00068523f

typedef struct {
    lv3 wi;     // unit direction from the shading point to the light
    lf dist;    // distance to the sampled point (RAY_TMAX_F for the environment)
    lv3 Le;     // radiance (intensity / d^2 for a point light) arriving along -wi
    lf pdf;     // solid-angle pdf times pmf (delta lights: the pmf)
    li delta;   // a delta light (mask)
} LightSample;

// The light of selection number u in [0, 1): column i = floor(u n), kept with
// probability table[i].x (tested with the fraction u n - i, itself uniform), else its alias.
inline li light_select(const SceneData* sd, lf u) {
    lf x = u * (float)sd->n_lights;
    li i = lf_to_li(x);
    i = i < sd->n_lights - 1 ? i : LI(sd->n_lights - 1);
    lf f = x - li_to_lf(i);
    lf keep, alias;
    if (LIGHT_TABLES(sd)) {
        keep = lane_table(LT_ROW(sd, LT_ALIAS_KEEP), i);
        alias = lane_table(LT_ROW(sd, LT_ALIAS_INDEX), i);
    } else {
        __global const float* t = (__global const float*)sd->light_table;
        keep = gather_f(t, i << 1);
        alias = gather_f(t + 1, i << 1);
    }
    return f < keep ? i : lf_as_li(alias);
}

// The fields of light `light` (per lane) that sampling and pdfs read: from the
// lane tables where the scene has few lights, else from the light records.
typedef struct {
    li type;
    li index;    // the emitting triangle or sphere
    li flags;
    lf pmf;
    lv3 Le;
    lf area;
} LightHead;

inline LightHead light_head(const SceneData* sd, li light) {
    LightHead h;
    if (LIGHT_TABLES(sd)) {
        h.type = lf_to_li(lane_table(LT_ROW(sd, LT_LIGHT_TYPE), light));
        h.index = lf_to_li(lane_table(LT_ROW(sd, LT_LIGHT_INDEX), light));
        h.flags = lf_to_li(lane_table(LT_ROW(sd, LT_LIGHT_FLAGS), light));
        h.pmf = lane_table(LT_ROW(sd, LT_LIGHT_PMF), light);
        h.Le = lane_table3(LT_ROW(sd, LT_LIGHT_LE), light);
        h.area = lane_table(LT_ROW(sd, LT_LIGHT_AREA), light);
    } else {
        const lv4 a = gather_f4(sd->lights, LIGHT_REC_FLOAT4S * light);                      // type index flags pmf
        const lv4 c = gather_f4(sd->lights, LIGHT_REC_FLOAT4S * light + LIGHT_REC_LE / 4);  // le area
        h.type = lf_to_li(a.x);
        h.index = lf_to_li(a.y);
        h.flags = lf_to_li(a.z);
        h.pmf = a.w;
        h.Le = v4_xyz(c);
        h.area = c.w;
    }
    return h;
}

// Emitting triangle `tri` of light `light`: p0, the edges p1 - p0, p2 - p0 and the unit normal.
inline void light_triangle(const SceneData* sd, li light, li tri, lv3* p0, lv3* e1, lv3* e2, lv3* n) {
    if (LIGHT_TABLES(sd)) {
        *p0 = lane_table3(LT_ROW(sd, LT_LIGHT_P), light);
        *e1 = lane_table3(LT_ROW(sd, LT_LIGHT_E1), light);
        *e2 = lane_table3(LT_ROW(sd, LT_LIGHT_E2), light);
        *n = lane_table3(LT_ROW(sd, LT_LIGHT_N), light);
    } else {
        const li t3 = 3 * tri;
        *p0 = gather_f3(sd->tri_verts, t3);
        *e1 = v3_sub(gather_f3(sd->tri_verts, t3 + 1), *p0);
        *e2 = v3_sub(gather_f3(sd->tri_verts, t3 + 2), *p0);
        *n = v3_normalize(v3_cross(*e1, *e2));
    }
}

// Whether lights of type `type` are area emitters (a point on a surface, one-sided unless flagged two-sided).
#define LIGHT_IS_AREA(type) (((type) == LIGHT_TRIANGLE) | ((type) == LIGHT_SPHERE) | ((type) == LIGHT_DISK))

// A uniform point on the emitting disk of light `light` and its unit normal (the emitting side). The
// disk's triangle `tri` is A = (c - a - b, c + a - b, c + a + b) of its bounding square (worker/bvh/disks.py):
// its p0 = c - a - b, e1 = 2a, e2 = 2a + 2b give c = p0 + e2 / 2, a = e1 / 2, b = (e2 - e1) / 2, and the
// point is c + x a + y b for (x, y) uniform on the unit disk (an affine map keeps it uniform: pdf 1/area).
// Shared by next-event estimation, photon emission and bdpt.
inline void light_disk_point(const SceneData* sd, li light, li tri, lv2 u, lv3* p, lv3* n) {
    lv3 p0, e1, e2;
    light_triangle(sd, light, tri, &p0, &e1, &e2, n);
    const lv2 xy = square_to_disk_concentric(u);
    const lv3 c = v3_madd(p0, e2, LF(0.5f));
    *p = v3_add(c, v3_add(v3_scale(e1, 0.5f * xy.x), v3_scale(v3_sub(e2, e1), 0.5f * xy.y)));
}

// Emitting sphere `index` of light `light`: (centre, radius).
inline lv4 light_sphere(const SceneData* sd, li light, li index) {
    if (LIGHT_TABLES(sd)) {
        const lv3 c = lane_table3(LT_ROW(sd, LT_LIGHT_P), light);
        return v4(c.x, c.y, c.z, lane_table(LT_ROW(sd, LT_LIGHT_E1), light));
    }
    return gather_f4(sd->spheres, index);
}

#ifdef SCENE_MOTION
// Moving emitters (PRIM_FLAG_MOVING in the light's flags; built with -DSCENE_MOTION only, so that still lights
// keep their code and bits). The light's geometry at the sample's time comes from the light motion table
// (kernels/layout/lights.py: rows after the records, worker/light_motion.py), the very words the BVH's segment
// records interpolate: at time u its segment is the one whose float32 [t_lo, t_hi) holds u (found by direct index
// j = floor(u (K - 1)), then one step down or up where rounding put u across a bound), and the geometry is
// start + s change at the segment's own time s = (u - t_lo) / (t_hi - t_lo), as the intersectors form it.
inline li light_motion_row(const SceneData* sd, li light, lf time, li moving, li rows, lf* s) {
    const lv4 m = gather_f4(sd->lights, LIGHT_REC_FLOAT4S * (moving ? light : LI(0)) + LIGHT_REC_MOTION / 4);
    const li segs = moving ? lf_to_li(m.y) : LI(1);
    li j = lf_to_li(time * li_to_lf(segs));
    j = j > segs - 1 ? segs - 1 : j;
    j = j < 0 ? LI(0) : j;
    const li first = moving ? lf_as_li(m.x) : LI(0);
    li row = first + rows * j;
    lv4 iv = gather_f4(sd->lights, row);  // (t_lo, t_hi, 1 / width, 0)
    const li down = moving & (time < iv.x) & (j > 0);
    const li up = moving & (time >= iv.y) & (j < segs - 1);
    if (lany(down | up)) {
        row = down ? row - rows : (up ? row + rows : row);
        iv = gather_f4(sd->lights, row);
    }
    *s = (time - iv.x) * iv.z;
    return row;
}

// A moving triangle's (p0, e1, e2) or a moving disk's (c, a, b) at `time` (lanes `moving`).
inline void light_moving_surface(const SceneData* sd, li light, lf time, li moving, lv3* g0, lv3* g1, lv3* g2) {
    lf s;
    const li r = light_motion_row(sd, light, time, moving, LI(LIGHT_MOTION_SURFACE_ROWS), &s);
    *g0 = v3_add(gather_f3(sd->lights, r + 1), v3_scale(gather_f3(sd->lights, r + 4), s));
    *g1 = v3_add(gather_f3(sd->lights, r + 2), v3_scale(gather_f3(sd->lights, r + 5), s));
    *g2 = v3_add(gather_f3(sd->lights, r + 3), v3_scale(gather_f3(sd->lights, r + 6), s));
}

// A moving sphere's (centre, radius) at `time` (lanes `moving`): as geometry/ellipsoid_intersector.cl forms it.
inline lv4 light_moving_sphere(const SceneData* sd, li light, lf time, li moving) {
    lf s;
    const li r = light_motion_row(sd, light, time, moving, LI(LIGHT_MOTION_SPHERE_ROWS), &s);
    const lv4 a = gather_f4(sd->lights, r + 1), b = gather_f4(sd->lights, r + 2);  // (c0, r0), (dc, r1)
    return v4(a.x + s * b.x, a.y + s * b.y, a.z + s * b.z, a.w + s * (b.w - a.w));
}

// A uniform point p on moving emitter `light` (a triangle or a disk, `disk` the disk lanes) at `time`, its unit
// normal n (the emitting side: the still light's, e1 x e2 or a x b) and its area there (a turn's chord or a scale
// changes it: the pdf is 1 / area at the time).
inline void light_moving_point(const SceneData* sd, li light, li disk, lf time, li moving, lv2 u, lv3* p, lv3* n, lf* area) {
    lv3 g0, g1, g2;
    light_moving_surface(sd, light, time, moving, &g0, &g1, &g2);
    const lv3 c = v3_cross(g1, g2);
    const lf len = v3_length(c);
    *n = v3_scale(c, 1.0f / len);
    const lv2 b = square_to_uniform_triangle(u);
    const lv3 tp = v3_add(g0, v3_add(v3_scale(g1, b.x), v3_scale(g2, b.y)));
    const lv2 xy = square_to_disk_concentric(u);
    const lv3 dp = v3_add(g0, v3_add(v3_scale(g1, xy.x), v3_scale(g2, xy.y)));
    *p = v3_sel(disk, dp, tp);
    *area = disk ? PI_F * len : 0.5f * len;
}

// A point, spot or directional light whose keyed state changes over the shutter (lanes `moving`), at `time`:
// its LIGHT_MOTION_POINT_ROWS rows at each of its K time steps (evenly spaced over the shutter: worker/light_keys.py),
// linear between them, the axis renormalised and the angles' cosines taken after (a linear angle track is exact).
typedef struct {
    lv3 p;          // a point or spot light's position
    lv3 axis;       // a spot's axis, a directional light's travel direction (unit)
    lv3 Le;         // intensity or irradiance
    lf cos_outer;   // a spot's cos cutoff, a directional light's cos angular radius
    lf cos_inner;   // a spot's cos beam width
} MovingPointLight;

inline MovingPointLight light_moving_point_light(const SceneData* sd, li light, lf time, li moving) {
    const lv4 m = gather_f4(sd->lights, LIGHT_REC_FLOAT4S * (moving ? light : LI(0)) + LIGHT_REC_MOTION / 4);
    const li segs = moving ? lf_to_li(m.y) : LI(1);
    const lf x = time * li_to_lf(segs);
    li j = lf_to_li(x);
    j = j > segs - 1 ? segs - 1 : j;
    j = j < 0 ? LI(0) : j;
    const lf f = x - li_to_lf(j);
    const li r = (moving ? lf_as_li(m.x) : LI(0)) + LIGHT_MOTION_POINT_ROWS * j;
    const li r1 = r + LIGHT_MOTION_POINT_ROWS;
    const lv4 p0 = gather_f4(sd->lights, r), p1 = gather_f4(sd->lights, r1);          // position, outer angle
    const lv4 a0 = gather_f4(sd->lights, r + 1), a1 = gather_f4(sd->lights, r1 + 1);  // axis, inner angle
    const lv3 e0 = gather_f3(sd->lights, r + 2), e1 = gather_f3(sd->lights, r1 + 2);  // intensity
    MovingPointLight out;
    out.p = v3_add(v4_xyz(p0), v3_scale(v3_sub(v4_xyz(p1), v4_xyz(p0)), f));
    out.axis = v3_normalize(v3_add(v4_xyz(a0), v3_scale(v3_sub(v4_xyz(a1), v4_xyz(a0)), f)));
    out.Le = v3_add(e0, v3_scale(v3_sub(e1, e0), f));
    out.cos_outer = cos(p0.w + (p1.w - p0.w) * f);
    out.cos_inner = cos(a0.w + (a1.w - a0.w) * f);
    return out;
}

// The area at `time` of moving emitter `light` (a triangle or a disk, `disk` the disk lanes).
inline lf light_moving_area(const SceneData* sd, li light, li disk, lf time, li moving) {
    lv3 g0, g1, g2;
    light_moving_surface(sd, light, time, moving, &g0, &g1, &g2);
    const lf len = v3_length(v3_cross(g1, g2));
    return disk ? PI_F * len : 0.5f * len;
}
#endif

// A uniform point on the emitting triangle of light `light` (triangle `tri`) and its
// unit normal (the emitting side). Shared by next-event estimation and photon emission.
inline void light_triangle_point(const SceneData* sd, li light, li tri, lv2 u, lv3* p, lv3* n) {
    lv3 p0, e1, e2;
    light_triangle(sd, light, tri, &p0, &e1, &e2, n);
    const lv2 b = square_to_uniform_triangle(u);
    *p = v3_add(p0, v3_add(v3_scale(e1, b.x), v3_scale(e2, b.y)));
}

inline lf sphere_cone_pdf(lv3 x, lv4 sph) {
    lv3 dc = v3_sub(v4_xyz(sph), x);
    lf d2 = v3_dot(dc, dc);
    lf sin2_max = sph.w * sph.w / d2;
    lf one_minus_cos = sin2_max < SMALL_SIN2_F ? 0.5f * sin2_max : 1.0f - lf_safe_sqrt(1.0f - sin2_max);
    return 1.0f / (TWO_PI_F * one_minus_cos);
}

// Solid-angle pdf (times pmf) of reaching emitter `light` at point p (normal n) from x, at the sample's `time`
// over the shutter (a moving emitter's area and sphere cone are those at the time; still lights ignore it).
inline lf light_pdf_at(const SceneData* sd, li light, lv3 x, lv3 p, lv3 n, lf time) {
    const LightHead h = light_head(sd, light);
    lf area = h.area;
#ifdef SCENE_MOTION
    const li moving = (h.flags & PRIM_FLAG_MOVING) != 0;
    const li msurf = moving & ((h.type == LIGHT_TRIANGLE) | (h.type == LIGHT_DISK));
    if (lany(msurf)) area = msurf ? light_moving_area(sd, light, h.type == LIGHT_DISK, time, msurf) : area;
#endif
    lv3 d = v3_sub(p, x);
    lf d2 = v3_dot(d, d);
    lf cosl = lf_abs(v3_dot(n, d)) * lf_rsqrt(d2);
    lf area_pdf = cosl > 0.0f ? h.pmf * d2 / (area * cosl) : LF(0.0f);
    lf pdf = ((h.type == LIGHT_TRIANGLE) | (h.type == LIGHT_DISK)) ? area_pdf : LF(0.0f);
    li sph = h.type == LIGHT_SPHERE;
    if (lany(sph)) {
        lv4 s = light_sphere(sd, light, sph ? h.index : LI(0));
#ifdef SCENE_MOTION
        const li msph = moving & sph;
        if (lany(msph)) {
            const lv4 ms = light_moving_sphere(sd, light, time, msph);
            s = v4(msph ? ms.x : s.x, msph ? ms.y : s.y, msph ? ms.z : s.z, msph ? ms.w : s.w);
            const lf ar = 4.0f * PI_F * ms.w * ms.w;
            area_pdf = msph ? (cosl > 0.0f ? h.pmf * d2 / (ar * cosl) : LF(0.0f)) : area_pdf;
        }
#endif
        lv3 dc = v3_sub(v4_xyz(s), x);
        li outside = v3_dot(dc, dc) > s.w * s.w * 1.0001f;
        lf sp = outside ? h.pmf * sphere_cone_pdf(x, s) : area_pdf;
        pdf = sph ? sp : pdf;
    }
    return pdf;
}

// Mitsuba 3's spot falloff of the angle theta off the axis (cos_t = cos theta):
// 1 inside the beam, then (cutoff - theta) / (cutoff - beam) to 0 at the cutoff.
inline lf spot_falloff(lf cos_t, lf cos_outer, lf cos_inner) {
    lf theta = acos(lf_min(lf_max(cos_t, LF(-1.0f)), LF(1.0f)));
    lf cutoff = acos(LF(cos_outer)), beam = acos(LF(cos_inner));
    lf w = cutoff > beam ? (cutoff - theta) / (cutoff - beam) : LF(1.0f);
    w = cos_t >= cos_inner ? LF(1.0f) : w;
    return cos_t > cos_outer ? w : LF(0.0f);
}

// The environment light's image: an Envmap with width 0 where it has none.
inline Envmap environment_image(const SceneData* sd) {
    Envmap e;
    e.width = 0;
    if (sd->env_light >= 0 && sd->lights[LIGHT_REC_FLOAT4S * sd->env_light].y > 0.5f) e = envmap_of(sd->envmap);
    return e;
}

inline float environment_pmf(const SceneData* sd) {
    return sd->env_light < 0 ? 0.0f : sd->lights[LIGHT_REC_FLOAT4S * sd->env_light + LIGHT_REC_PMF / 4].w;
}

inline float environment_pdf(const SceneData* sd) {
    if (sd->env_light < 0) return 0.0f;
    return sd->lights[LIGHT_REC_FLOAT4S * sd->env_light + LIGHT_REC_PMF / 4].w * INV_4PI_F;
}

inline float3 environment_radiance(const SceneData* sd) {
    if (sd->env_light < 0) return (float3)(0.0f);
    return sd->lights[LIGHT_REC_FLOAT4S * sd->env_light + LIGHT_REC_LE / 4].xyz;
}

// One light sample seen from x at the sample's `time` over the shutter (a moving emitter is sampled where it is
// then; still lights ignore it); returns the mask of lanes with a sample.
inline li light_sample(const SceneData* sd, lv3 x, lf time, lf u_sel, lv2 u, LightSample* ls) {
    ls->wi = ls->Le = v3_splat(LF(0.0f));
    ls->dist = LF(0.0f);
    ls->pdf = LF(0.0f);
    ls->delta = LI(0);
    if (sd->n_lights == 0) return LI(0);
    li light = light_select(sd, u_sel);
    const LightHead hd = light_head(sd, light);
    li type = hd.type;
    li index = hd.index;
    li flags = hd.flags;
    lf pmf = hd.pmf;
    li ok = pmf > 0.0f;

    // Area emitters and point lights: a point p (normal n), then the direction to it.
    lv3 p = v3_splat(LF(0.0f)), n = v3_splat(LF(1.0f));
    lf pdf = LF(0.0f);
    li is = (type == LIGHT_TRIANGLE) | (type == LIGHT_DISK);
    // Where every lane took a triangle or disk (a scene of area lights: the Cornell box), the
    // direction's d, d2, |d| and 1 / |d| below are the area branch's: kept, not computed again
    // (a square root and a division on the path to the shadow ray; the same floats, where
    // lf_rsqrt is 1 / lf_sqrt: not with AVX-512's estimate, LANE_HAVE_RSQRT).
#ifdef LANE_HAVE_RSQRT
    const int all_area = 0;
#else
    const int all_area = lall(is);
#endif
    lv3 d_area = v3_splat(LF(0.0f));
    lf d2_area = LF(0.0f), dist_area = LF(0.0f), inv_area = LF(0.0f);
    if (lany(is)) {
        lv3 tp, tn, dp, dn;
        lf area = hd.area;
        light_triangle_point(sd, light, is ? index : LI(0), u, &tp, &tn);
        const li disk = type == LIGHT_DISK;
        if (lany(disk)) {
            light_disk_point(sd, light, is ? index : LI(0), u, &dp, &dn);
            tp = v3_sel(disk, dp, tp);
            tn = v3_sel(disk, dn, tn);
        }
#ifdef SCENE_MOTION
        const li moving = is & ((flags & PRIM_FLAG_MOVING) != 0);
        if (lany(moving)) {
            lv3 mp, mn;
            lf marea;
            light_moving_point(sd, light, disk, time, moving, u, &mp, &mn, &marea);
            tp = v3_sel(moving, mp, tp);
            tn = v3_sel(moving, mn, tn);
            area = moving ? marea : area;
        }
#endif
        lv3 d = v3_sub(tp, x);
        lf d2 = v3_dot(d, d);
#ifdef LANE_HAVE_RSQRT
        const lf inv_d = lf_rsqrt(d2);
#else
        dist_area = lf_sqrt(d2);
        const lf inv_d = 1.0f / dist_area;   // lf_rsqrt(d2)
#endif
        lf cosl = lf_abs(v3_dot(tn, d)) * inv_d;
        d_area = d;
        d2_area = d2;
        inv_area = inv_d;
        p = v3_sel(is, tp, p);
        n = v3_sel(is, tn, n);
        pdf = is ? pmf * d2 / (area * cosl) : pdf;
        ok &= !is | (cosl > 0.0f);
    }
    is = type == LIGHT_SPHERE;
    if (lany(is)) {
        lv4 sph = light_sphere(sd, light, is ? index : LI(0));
        lf sarea = hd.area;
#ifdef SCENE_MOTION
        const li moving = is & ((flags & PRIM_FLAG_MOVING) != 0);
        if (lany(moving)) {
            const lv4 ms = light_moving_sphere(sd, light, time, moving);
            sph = v4(moving ? ms.x : sph.x, moving ? ms.y : sph.y, moving ? ms.z : sph.z, moving ? ms.w : sph.w);
            sarea = moving ? 4.0f * PI_F * ms.w * ms.w : sarea;
        }
#endif
        lv3 centre = v4_xyz(sph);
        lv3 dc = v3_sub(centre, x);
        lf dc2 = v3_dot(dc, dc);
        lf r = sph.w;
        li outside = dc2 > r * r * 1.0001f;
        lv3 sn = v3_splat(LF(0.0f));
        lf spdf = LF(0.0f);
        li sok = LMASK(1);
        if (lany(outside & is)) {
            lf sin2_max = r * r / dc2;
            lf sin_max = lf_sqrt(sin2_max);
            lf cos_max = lf_safe_sqrt(1.0f - sin2_max);
            lf one_minus_cos = 1.0f - cos_max;
            lf cos_t = (cos_max - 1.0f) * u.x + 1.0f;
            lf sin2_t = 1.0f - cos_t * cos_t;
            li small = sin2_max < SMALL_SIN2_F;
            sin2_t = small ? sin2_max * u.x : sin2_t;
            cos_t = small ? lf_sqrt(1.0f - sin2_t) : cos_t;
            one_minus_cos = small ? 0.5f * sin2_max : one_minus_cos;
            // Angle alpha at the sphere centre between -axis and the sampled point.
            lf cos_a = sin2_t / sin_max + cos_t * lf_safe_sqrt(1.0f - sin2_t / sin2_max);
            lf sin_a = lf_safe_sqrt(1.0f - cos_a * cos_a);
            lv2 sc = sincos_2pi(u.y);
            lv3 axis = v3_scale(dc, lf_rsqrt(dc2));
            lv3 t, bt;
            onb_from_normal(axis, &t, &bt);
            lv3 w = to_world(v3(sin_a * sc.y, sin_a * sc.x, cos_a), t, bt, axis);
            sn = v3_neg(w);
            spdf = pmf / (TWO_PI_F * one_minus_cos);
        }
        if (lany((!outside) & is)) {
            lv3 un = square_to_uniform_sphere(u);
            lv3 up = v3_madd(centre, un, r);
            lv3 d = v3_sub(up, x);
            lf d2 = v3_dot(d, d);
            lf cosl = lf_abs(v3_dot(un, d)) * lf_rsqrt(d2);
            sn = v3_sel(outside, sn, un);
            spdf = outside ? spdf : pmf * d2 / (sarea * cosl);
            sok = outside | (cosl > 0.0f);
        }
        lv3 sp = v3_madd(centre, sn, r);
        sn = v3_sel((flags & PRIM_FLAG_FLIPPED) != 0, v3_neg(sn), sn);
        p = v3_sel(is, sp, p);
        n = v3_sel(is, sn, n);
        pdf = is ? spdf : pdf;
        ok &= !is | sok;
    }
    li point = (type == LIGHT_POINT) | (type == LIGHT_SPOT);
    if (lany(point))
        p = v3_sel(point, LIGHT_TABLES(sd) ? lane_table3(LT_ROW(sd, LT_LIGHT_P), light) : gather_f3(sd->lights, LIGHT_REC_FLOAT4S * light + LIGHT_REC_POSITION / 4), p);
    lv3 Le = hd.Le;
#ifdef SCENE_MOTION
    // a point, spot or directional light keyed over the shutter: its state at the time
    const li pmoving = (point | (type == LIGHT_DIRECTIONAL)) & ((flags & PRIM_FLAG_MOVING) != 0);
    MovingPointLight ml;
    ml.p = ml.axis = ml.Le = v3_splat(LF(0.0f));
    ml.cos_outer = ml.cos_inner = LF(1.0f);
    if (lany(pmoving)) {
        ml = light_moving_point_light(sd, light, time, pmoving);
        p = v3_sel(pmoving & point, ml.p, p);
        Le = v3_sel(pmoving, ml.Le, Le);
    }
#endif

    lv3 d;
    lf d2, dist, inv;
    if (all_area) {   // (p is the area branch's point in every lane; lf_rsqrt is 1 / lf_sqrt here)
        d = d_area;
        d2 = d2_area;
        dist = dist_area;
        inv = inv_area;
    } else {
        d = v3_sub(p, x);
        d2 = v3_dot(d, d);
        dist = lf_sqrt(d2);
        inv = 1.0f / dist;
    }
    ok &= dist > 0.0f;
    ls->wi = v3_scale(d, inv);
    ls->dist = dist;
    ls->Le = Le;
#ifdef SCENE_MAPS
    ls->Le = v3_mul(ls->Le, light_emission_scale(sd, type, index, p));  // a textured emitter (scene/surface_maps.cl)
#endif
    ls->pdf = pdf;
    // One-sided emitters radiate along their normal only.
    li area = LIGHT_IS_AREA(type);
    ok &= !area | (v3_dot(n, ls->wi) < 0.0f) | ((flags & PRIM_FLAG_EMIT_TWO_SIDED) != 0);
    if (lany(point)) {
        lf falloff = LF(1.0f);
        li spot = type == LIGHT_SPOT;
        if (lany(spot)) {
            const li rec = LIGHT_REC_FLOAT4S * (spot ? light : LI(0));
            const lv4 pc = gather_f4(sd->lights, rec + LIGHT_REC_POSITION / 4);   // position, cos_outer
            const lv4 dc = gather_f4(sd->lights, rec + LIGHT_REC_DIRECTION / 4);  // axis, cos_inner
            lv3 spot_axis = v4_xyz(dc);
            lf cos_outer = pc.w, cos_inner = dc.w;
#ifdef SCENE_MOTION
            spot_axis = v3_sel(pmoving, ml.axis, spot_axis);  // (a keyed spot's axis and cone at the time)
            cos_outer = pmoving ? ml.cos_outer : cos_outer;
            cos_inner = pmoving ? ml.cos_inner : cos_inner;
#endif
            lf f = spot_falloff(-v3_dot(spot_axis, ls->wi), cos_outer, cos_inner);
            falloff = spot ? f : falloff;
        }
        ls->Le = v3_sel(point, v3_scale(Le, falloff / d2), ls->Le);
        ls->pdf = point ? pmf : ls->pdf;
        ls->delta = point;
    }
    li sun = type == LIGHT_DIRECTIONAL;
    if (lany(sun)) {
        const li rec = LIGHT_REC_FLOAT4S * (sun ? light : LI(0));
        lf cos_r = gather_f4(sd->lights, rec + LIGHT_REC_POSITION / 4).w;
        lv3 axis = v3_neg(gather_f3(sd->lights, rec + LIGHT_REC_DIRECTION / 4));   // toward the sun
#ifdef SCENE_MOTION
        axis = v3_sel(pmoving, v3_neg(ml.axis), axis);  // (a keyed sun's direction and disk at the time)
        cos_r = pmoving ? ml.cos_outer : cos_r;
#endif
        lv3 t, bt;
        onb_from_normal(axis, &t, &bt);
        const lv3 w = to_world(square_to_uniform_cone(u, cos_r), t, bt, axis);
        ls->wi = v3_sel(sun, v3_sel(cos_r < 1.0f, w, axis), ls->wi);
        ls->dist = sun ? LF(RAY_TMAX_F) : ls->dist;
        ls->Le = v3_sel(sun, v3_scale(Le, 2.0f / (1.0f + cos_r)), ls->Le);
        ls->pdf = sun ? pmf : ls->pdf;
        ls->delta |= sun;
        ok = sun ? pmf > 0.0f : ok;
    }
    li env = type == LIGHT_ENVIRONMENT;
    if (lany(env)) {
        lv3 wi = square_to_uniform_sphere(u);
        lf epdf = LF(INV_4PI_F);
        const Envmap e = environment_image(sd);
        if (e.width > 0) {
            lv2 uv;
            wi = envmap_sample(&e, u, &uv, &epdf);
            ls->Le = v3_sel(env, envmap_eval_uv(&e, uv), ls->Le);
        }
        ls->wi = v3_sel(env, wi, ls->wi);
        ls->dist = env ? LF(RAY_TMAX_F) : ls->dist;
        ls->pdf = env ? pmf * epdf : ls->pdf;
        ok = env ? (pmf > 0.0f) & (epdf > 0.0f) : ok;
    }
    return ok;
}

// The shadow ray of a light sample taken at surface point p with geometric
// normal ng: the origin offset off the surface toward the light; toward a point
// (dist finite) the ray aims at it, d = target - origin, and stops short of it
// by more than the origin offset (tmax = 1 - 1e-4), else it is the direction.
inline void light_shadow_ray(lv3 p, lv3 ng, const LightSample* ls, lv3* o, lv3* d, lf* tmax) {
    *o = offset_origin(p, ng, ls->wi);
    li far = ls->dist >= RAY_TMAX_F;
    *d = v3_sel(far, ls->wi, v3_sub(v3_madd(p, ls->wi, far ? LF(0.0f) : ls->dist), *o));
    *tmax = far ? LF(RAY_TMAX_F) : LF(1.0f - 1.0e-4f);
}

// Next-event estimation up to the shadow test: a light sample from surface point
// p (frame tt, tb, ns; geometric normal ng on wo's side) at the sample's time over the shutter, the BSDF value f
// (cosine included) toward it and its shadow ray. Returns the lanes whose
// sample can contribute (above both the shading and the geometric surface, f > 0).
// Lanes in `through` (a transmitting, non-delta BSDF) also take samples below
// the surface (below both normals), so that a point, spot or sun light is seen
// through rough glass: BSDF sampling can never reach a delta light.
inline li nee_sample(const SceneData* sd, const Material* m, lv3 p, lv3 ng, lv3 tt, lv3 tb, lv3 ns, lv3 wo_l,
                     li through, lf time, lf u_sel, lv2 u, LightSample* ls, lv3* wi_l, lv3* f, lv3* so, lv3* sdir, lf* stmax) {
    li ok = light_sample(sd, p, time, u_sel, u, ls) & (ls->pdf > 0.0f);
    *wi_l = to_local(ls->wi, tt, tb, ns);
    // Reject directions on the wrong side of the true surface (shading-normal leaks).
    const lf gz = v3_dot(ls->wi, ng);
    ok &= ((wi_l->z > 0.0f) & (gz > 0.0f)) | (through & (wi_l->z < 0.0f) & (gz < 0.0f));
    *f = v3_splat(LF(0.0f));
    if (lany(ok)) *f = bsdf_eval(m, wo_l, *wi_l);
    ok &= v3_any_positive(*f);
    light_shadow_ray(p, ng, ls, so, sdir, stmax);
    return ok;
}

#if LANES == 1
// The shadow ray of light sample ls from p as a Ray of the intersection core.
inline Ray shadow_ray(float3 p, float3 ng, const LightSample* ls) {
    Ray r;
    light_shadow_ray(p, ng, ls, &r.o, &r.d, &r.tmax);
    return r;
}
#endif

#endif
