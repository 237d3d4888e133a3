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
    __global const float* radiance;         // height * width * 3: rgb, row 0 the top (v = 0)
    __global const float* marginal_cdf;     // height + 1
    __global const float* conditional_cdf;  // height * (width + 1)
    __global const float* pdf;              // height * width: p(u, v) of each texel
} Envmap;

// The Envmap of an environment image buffer (kernels/layout/lights.py: ENVMAP, written by
// worker/scene_compile.py: envmap_buffer): its header, then its arrays.
inline Envmap envmap_of(__global const float* buf) {
    Envmap e;
    e.width = (int)buf[ENVMAP_HDR_WIDTH];
    e.height = (int)buf[ENVMAP_HDR_HEIGHT];
    e.radiance = buf + (int)buf[ENVMAP_HDR_RADIANCE];
    e.pdf = buf + (int)buf[ENVMAP_HDR_PDF];
    e.marginal_cdf = buf + (int)buf[ENVMAP_HDR_MARGINAL];
    e.conditional_cdf = buf + (int)buf[ENVMAP_HDR_CONDITIONAL];
    __global const float* r = buf + ENVMAP_HDR_ROWS;
    e.r0 = (float3)(r[0], r[1], r[2]);
    e.r1 = (float3)(r[3], r[4], r[5]);
    e.r2 = (float3)(r[6], r[7], r[8]);
    return e;
}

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

// The rgb of texel (row, col).
inline lv3 envmap_texel(const Envmap* e, li row, li col) {
    li k = 3 * (row * e->width + col);
    return v3(gather_f(e->radiance, k), gather_f(e->radiance, k + 1), gather_f(e->radiance, k + 2));
}

// The radiance at (u, v), looked up bilinearly as Mitsuba 3 does (measured by
// tests/test_envmap_sampling.py): texel (row j, column i) sits at
// u = (i + 0.5) / W, v = j / (H - 1); u wraps around, v clamps at the poles.
inline lv3 envmap_eval_uv(const Envmap* e, lv2 uv) {
    lf x = uv.x * (float)e->width - 0.5f;
    lf y = uv.y * (float)(e->height - 1);
    lf x0f = floor(x), y0f = floor(y);
    lf fx = x - x0f, fy = y - y0f;
    li i0 = lf_to_li(x0f), j0 = lf_to_li(y0f);
    i0 = i0 < 0 ? i0 + e->width : i0;
    i0 = i0 >= e->width ? i0 - e->width : i0;
    i0 = i0 < 0 ? LI(0) : (i0 > e->width - 1 ? LI(e->width - 1) : i0);
    li i1 = i0 + 1;
    i1 = i1 >= e->width ? LI(0) : i1;
    j0 = j0 < 0 ? LI(0) : (j0 > e->height - 1 ? LI(e->height - 1) : j0);
    fy = y0f < 0.0f ? LF(0.0f) : fy;
    li j1 = j0 + 1;
    j1 = j1 > e->height - 1 ? LI(e->height - 1) : j1;
    lv3 a = v3_add(v3_scale(envmap_texel(e, j0, i0), 1.0f - fx), v3_scale(envmap_texel(e, j0, i1), fx));
    lv3 b = v3_add(v3_scale(envmap_texel(e, j1, i0), 1.0f - fx), v3_scale(envmap_texel(e, j1, i1), fx));
    return v3_add(v3_scale(a, 1.0f - fy), v3_scale(b, fy));
}

// The radiance arriving from world direction d (d from the scene toward the environment).
inline lv3 envmap_eval(const Envmap* e, lv3 d) {
    return envmap_eval_uv(e, envmap_dir_to_uv(envmap_to_local(e, d)));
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
