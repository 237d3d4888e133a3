// Texture lookup: the reflectance of a textured material at a surface's (u, v)
// (service/scene/textures.py is the manual; worker/texture_atlas.py packs them).
//
//   texels    float4 per texel, linear RGB (w unused), every texture's rows top
//             first, one texture after another
//   tex_info  float4 x2 per texture: (offset, width, height, flags) as int bits,
//             (scale u, scale v, 0, 0)
// flags: bit 0 nearest (else bilinear).
//
// The lookup point (su u, sv v) repeats outside [0, 1); texel row 0 is v = 1 (the
// top of the picture, as OBJ texture coordinates run). Bilinear filtering wraps
// around the edges, as the repetition does.
// Lane-generic (core/lanes.cl).
#ifndef TEXTURES_TEXTURE_LOOKUP_CL
#define TEXTURES_TEXTURE_LOOKUP_CL

#include "core/lanes.cl"

#define TEX_FLAG_NEAREST 1

// floor for |x| < 2^31 (operators only: PoCL 3.0 calls builtins out of line).
inline lf lf_floor(lf x) {
    lf t = li_to_lf(lf_to_li(x));
    return t > x ? t - 1.0f : t;
}

// i mod n for i in [-n, 2n).
inline li tex_wrap(li i, li n) { return i < 0 ? i + n : (i >= n ? i - n : i); }

inline lv3 tex_texel(__global const float4* texels, li offset, li w, li x, li y) {
    return gather_f3(texels, offset + y * w + x);
}

// The RGB of texture `tex` (valid in every lane) at (u, v).
inline lv3 texture_eval(__global const float4* texels, __global const float4* info, li tex, lv2 uv) {
    const lv4 a = gather_f4(info, 2 * tex);
    const lv4 b = gather_f4(info, 2 * tex + 1);
    const li offset = lf_as_li(a.x), w = lf_as_li(a.y), h = lf_as_li(a.z), flags = lf_as_li(a.w);
    lf s = uv.x * b.x, t = uv.y * b.y;
    s = s - lf_floor(s);
    t = t - lf_floor(t);
    // texel space: x right from the left edge, y down from the top (v = 1)
    const lf px = s * li_to_lf(w), py = (1.0f - t) * li_to_lf(h);
    const li nearest = (flags & TEX_FLAG_NEAREST) != 0;
    lv3 c;
    if (lall(nearest)) {
        li x = lf_to_li(px), y = lf_to_li(py);
        x = x >= w ? w - 1 : x;
        y = y >= h ? h - 1 : y;
        c = tex_texel(texels, offset, w, x, y);
    } else {
        // bilinear between the four texel centres around (px, py)
        const lf fx0 = lf_floor(px - 0.5f), fy0 = lf_floor(py - 0.5f);
        const lf fx = px - 0.5f - fx0, fy = py - 0.5f - fy0;
        li x0 = tex_wrap(lf_to_li(fx0), w), y0 = tex_wrap(lf_to_li(fy0), h);
        li x1 = tex_wrap(x0 + 1, w), y1 = tex_wrap(y0 + 1, h);
        // nearest lanes of a mixed packet: the texel that holds (px, py), with full weight
        const li xn = lf_to_li(px), yn = lf_to_li(py);
        x0 = nearest ? (xn >= w ? w - 1 : xn) : x0;
        y0 = nearest ? (yn >= h ? h - 1 : yn) : y0;
        const lf wx = nearest ? LF(0.0f) : fx, wy = nearest ? LF(0.0f) : fy;
        const lv3 c00 = tex_texel(texels, offset, w, x0, y0), c10 = tex_texel(texels, offset, w, x1, y0);
        const lv3 c01 = tex_texel(texels, offset, w, x0, y1), c11 = tex_texel(texels, offset, w, x1, y1);
        const lv3 top = v3_add(v3_scale(c00, 1.0f - wx), v3_scale(c10, wx));
        const lv3 bottom = v3_add(v3_scale(c01, 1.0f - wx), v3_scale(c11, wx));
        c = v3_add(v3_scale(top, 1.0f - wy), v3_scale(bottom, wy));
    }
    return c;
}

// atan(x) for |x| <= 1 (Abramowitz & Stegun 4.4.49: |error| < 1e-5 rad).
inline lf tex_atan_unit(lf x) {
    const lf x2 = x * x;
    return x * (0.9998660f + x2 * (-0.3302995f + x2 * (0.1801410f + x2 * (-0.0851330f + x2 * 0.0208351f))));
}

// atan2(y, x) in (-pi, pi] from the octant and tex_atan_unit.
inline lf tex_atan2(lf y, lf x) {
    const lf ax = lf_abs(x), ay = lf_abs(y);
    const li swap = ay > ax;
    const lf num = swap ? ax : ay, den = swap ? ay : ax;
    lf r = tex_atan_unit(den > 0.0f ? num / den : LF(0.0f));
    r = swap ? 1.57079633f - r : r;
    r = x < 0.0f ? 3.14159265f - r : r;
    return y < 0.0f ? -r : r;
}

// acos(x) for x in [-1, 1] (Abramowitz & Stegun 4.4.45: |error| < 7e-5 rad).
inline lf tex_acos(lf x) {
    const lf ax = lf_min(lf_abs(x), LF(1.0f));
    const lf r = lf_sqrt(1.0f - ax) * (1.5707288f + ax * (-0.2121144f + ax * (0.0742610f + ax * -0.0187293f)));
    return x < 0.0f ? 3.14159265f - r : r;
}

// Sphere (u, v) of the outward unit normal n: u around the y axis, v from the bottom.
inline lv2 sphere_uv(lv3 n) {
    const lf u = 0.5f + tex_atan2(n.x, n.z) * (1.0f / (2.0f * 3.14159265f));
    const lf v = tex_acos(-n.y) * (1.0f / 3.14159265f);
    return v2(u, v);
}

#endif
