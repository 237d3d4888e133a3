// Importance sampling of an equirectangular HDR environment map: the device half
// of worker/envmap_distribution.py (read its docstring for the density).
//
// The mapping between directions and image coordinates (u, v) in [0, 1)^2 is
// Mitsuba 3's envmap convention (src/emitters/envmap.cpp), so that a scene
// renders alike in both:
//   +Y is up: v = theta / pi with theta = acos(d.y), image row 0 (v = 0) at +Y;
//   u = phi / (2 pi) with phi = atan2(d.x, -d.z) in [0, 2 pi): u = 0 looks
//   along -Z, u = 1/4 along +X, u = 1/2 along +Z, u = 3/4 along -X;
//   d = (sin theta sin phi, cos theta, -sin theta cos phi).
// d is the direction from the scene towards the environment, in world space;
// the map is rotated by `to_world` (a rotation, given as its three rows): the
// local direction is to_world^T d. (Mitsuba looks its bitmap up bilinearly with
// texel (row j, col i) at u = (i + 0.5) / W, v = j / (H - 1), measured by
// tests/test_envmap_sampling.py; the radiance lookup of phase 2 must filter the
// same way to match it. The sampling density here is piecewise constant over
// texels [i/W, (i+1)/W) x [j/H, (j+1)/H): any density that is positive where the
// radiance is stays unbiased.)
//
// Sampling (pbrt-v4 section A.5.2 "Piecewise-Constant 2D Distributions"): v by
// inverting the marginal CDF of the rows, u by inverting the conditional CDF of
// that row, each by binary search for the interval and linearly within it (the
// sample is continuous inside the texel). Its density over (u, v) is the
// texel's p(u, v) = pdf[row * W + col]; in solid angle
//   pdf(omega) = p(u, v) / (2 pi^2 sin theta)
// (zero at the poles, where sin theta = 0).
//
// Lane-generic (core/lanes.cl): the searches run one gather per step on every lane.
#ifndef LIGHTS_ENVMAP_CL
#define LIGHTS_ENVMAP_CL

#include "core/lanes.cl"

typedef struct {
    float3 r0, r1, r2;  // the rows of to_world (a rotation)
    int width, height;
    __global const float* marginal_cdf;     // height + 1
    __global const float* conditional_cdf;  // height * (width + 1)
    __global const float* pdf;              // height * width: p(u, v) of each texel
} Envmap;

inline lv3 envmap_to_local(const Envmap* e, lv3 d) {
    // to_world^T d: the columns of to_world^T are its rows
    return v3(d.x * e->r0.x + d.y * e->r1.x + d.z * e->r2.x, d.x * e->r0.y + d.y * e->r1.y + d.z * e->r2.y,
              d.x * e->r0.z + d.y * e->r1.z + d.z * e->r2.z);
}

inline lv3 envmap_to_world(const Envmap* e, lv3 d) {
    return v3(d.x * e->r0.x + d.y * e->r0.y + d.z * e->r0.z, d.x * e->r1.x + d.y * e->r1.y + d.z * e->r1.z,
              d.x * e->r2.x + d.y * e->r2.y + d.z * e->r2.z);
}

// (u, v) of a local unit direction.
inline lv2 envmap_dir_to_uv(lv3 d) {
    lf phi = atan2(d.x, -d.z);
    lf u = phi * INV_2PI_F;
    u = u < 0.0f ? u + 1.0f : u;
    u = u >= 1.0f ? LF(0.0f) : u;
    lf v = acos(lf_min(lf_max(d.y, LF(-1.0f)), LF(1.0f))) * INV_PI_F;
    return v2(u, v);
}

// The local unit direction of (u, v); *sin_theta = sin(pi v).
inline lv3 envmap_uv_to_dir(lv2 uv, lf* sin_theta) {
    lv2 sp = sincos_2pi(uv.x);            // (sin phi, cos phi)
    lv2 st = sincos_2pi(0.5f * uv.y);     // (sin theta, cos theta), theta = pi v
    *sin_theta = st.x;
    return v3(st.x * sp.x, st.y, -st.x * sp.y);
}

// The interval i of cdf[0 .. n] (n + 1 entries, cdf[0] = 0, cdf[n] = 1) with
// cdf[i] <= u < cdf[i + 1], clamped to [0, n - 1] (pbrt-v4 FindInterval).
inline li envmap_find_interval(__global const float* cdf, li base, int n, lf u) {
    li first = LI(1), size = LI(n - 1);
    while (lany(size > 0)) {
        li hs = size >> 1;
        li middle = first + hs;
        li live = size > 0;
        lf c = gather_f(cdf, base + (live ? middle : LI(0)));
        li pred = live & (c <= u);
        first = pred ? middle + 1 : first;
        size = live ? (pred ? size - (hs + 1) : hs) : size;
    }
    li i = first - 1;
    i = i < 0 ? LI(0) : i;
    return i > n - 1 ? LI(n - 1) : i;
}

// The density p(u, v) of the texel holding (u, v).
inline lf envmap_uv_pdf(const Envmap* e, lv2 uv) {
    li col = lf_to_li(uv.x * (float)e->width);
    li row = lf_to_li(uv.y * (float)e->height);
    col = col < 0 ? LI(0) : (col > e->width - 1 ? LI(e->width - 1) : col);
    row = row < 0 ? LI(0) : (row > e->height - 1 ? LI(e->height - 1) : row);
    return gather_f(e->pdf, row * e->width + col);
}

// The solid-angle pdf of sampling world direction d.
inline lf envmap_pdf(const Envmap* e, lv3 d) {
    lv3 l = envmap_to_local(e, d);
    lv2 uv = envmap_dir_to_uv(l);
    lf sin_theta = lf_safe_sqrt(1.0f - l.y * l.y);
    lf p = envmap_uv_pdf(e, uv) / (2.0f * PI_F * PI_F * sin_theta);
    return sin_theta > 0.0f ? p : LF(0.0f);
}

// A world direction from u in [0,1)^2; *uv its image coordinates, *pdf its solid-angle pdf.
inline lv3 envmap_sample(const Envmap* e, lv2 u, lv2* uv, lf* pdf) {
    li row = envmap_find_interval(e->marginal_cdf, LI(0), e->height, u.y);
    lf c0 = gather_f(e->marginal_cdf, row), c1 = gather_f(e->marginal_cdf, row + 1);
    lf dv = c1 > c0 ? (u.y - c0) / (c1 - c0) : LF(0.5f);
    lf v = (li_to_lf(row) + lf_min(lf_max(dv, LF(0.0f)), LF(ONE_MINUS_EPS_F))) / (float)e->height;
    li base = row * (e->width + 1);
    li col = envmap_find_interval(e->conditional_cdf, base, e->width, u.x);
    lf d0 = gather_f(e->conditional_cdf, base + col), d1 = gather_f(e->conditional_cdf, base + col + 1);
    lf du = d1 > d0 ? (u.x - d0) / (d1 - d0) : LF(0.5f);
    lf uu = (li_to_lf(col) + lf_min(lf_max(du, LF(0.0f)), LF(ONE_MINUS_EPS_F))) / (float)e->width;
    *uv = v2(uu, v);
    lf sin_theta;
    lv3 l = envmap_uv_to_dir(*uv, &sin_theta);
    lf p = gather_f(e->pdf, row * e->width + col) / (2.0f * PI_F * PI_F * sin_theta);
    *pdf = sin_theta > 0.0f ? p : LF(0.0f);
    return envmap_to_world(e, l);
}

#endif
