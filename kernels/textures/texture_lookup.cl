// Texture lookup: the reflectance of a textured material at a surface's (u, v)
// (service/scene/textures.py is the manual; worker/texture_atlas.py packs them).
//
//   texels      float4 per texel, linear RGB (w unused): every mip level of every
//               texture, rows top first
//   tex_info    float4 x3 per texture: (offset, width, height, flags) as int bits,
//               (scale u, scale v, first level row as int bits, 0), (offset u, offset v, 0, 0)
//   tex_levels  float4 per mip level: (offset, width, height, 0) as int bits;
//               level 0 is the image, each next one half the size (box filtered)
// flags: bit 0 nearest (else bilinear), bits 1-2 u's and 3-4 v's wrap mode, bits 8-15 the
// number of mip levels.
//
// The lookup point (su u + ou, sv v + ov) is brought into [0, 1] by its axis's wrap mode:
// repeat (s - floor s), mirror (period 2, every other period reversed: glTF's
// MIRRORED_REPEAT, Mitsuba's mirror) or clamp (to [0, 1]: CLAMP_TO_EDGE); texel row 0 is
// v = 1 (the top of the picture, as OBJ texture coordinates run). Bilinear filtering
// wraps around the edges when repeating; mirror and clamp repeat the edge texel (on the
// mirrored lattice texel -1 is texel 0 and the blend is symmetric about the edge, so
// folding the point first and clamping the texel index is the mirrored lattice's blend).
//
// Mip level (Williams 1983, "Pyramidal parametrics"; pbrt-v4 §10.4.3): D = log2 L, with L the footprint's width in
// texels of level 0, blended linearly between levels floor(D) and floor(D) + 1.
// The footprint comes from a ray cone (the integrators: the pixel's spread angle
// times the distance along camera and specular segments, over |cos| at the hit,
// times the surface's (u, v) units per world unit); 0 selects level 0.
// Lane-generic (core/lanes.cl).
#ifndef TEXTURES_TEXTURE_LOOKUP_CL
#define TEXTURES_TEXTURE_LOOKUP_CL

#include "core/lanes.cl"

// TEX_FLAG_*, TEX_LEVELS_* and the records: kernels/layout/textures.py.

// floor for |x| < 2^31 (operators only: PoCL 3.0 calls builtins out of line).
inline lf lf_floor(lf x) {
    lf t = li_to_lf(lf_to_li(x));
    return t > x ? t - 1.0f : t;
}

// log2(x) for normal x > 0: the exponent, and ln of the mantissa in [1, 2) by a quartic
// (|error| < 1e-4: far below what a mip level needs).
inline lf lf_log2(lf x) {
    const li bits = lf_as_li(x);
    const lf e = li_to_lf(((bits >> 23) & 255) - 127);
    const lf m = li_as_lf((bits & 0x007FFFFF) | 0x3F800000);
    const lf ln_m = -1.7417939f + m * (2.8212026f + m * (-1.4699568f + m * (0.44717955f - 0.056570851f * m)));
    return e + 1.44269504f * ln_m;
}

// i mod n for i in [-n, 2n).
inline li tex_wrap(li i, li n) { return i < 0 ? i + n : (i >= n ? i - n : i); }

// The texel index i in [-1, n] of a bilinear blend: wrapped (repeat) or clamped to the edge
// (clamp, mirror). Whatever i (a NaN coordinate converts to any int), the result is in [0, n):
// never a read outside the image.
inline li tex_index(li i, li n, li mode) {
    const li edge = i < 0 ? LI(0) : (i >= n ? n - 1 : i);
    const li r = mode == TEX_WRAP_REPEAT ? tex_wrap(i, n) : edge;
    return r < 0 ? LI(0) : (r >= n ? n - 1 : r);
}

// The lookup coordinate s brought into [0, 1] by the wrap mode (TEX_WRAP_*).
inline lf tex_wrap_coord(lf s, li mode) {
    const lf repeat = s - lf_floor(s);
    const lf s_half = s * 0.5f;
    const lf r2 = 2.0f * (s_half - lf_floor(s_half));  // s mod 2, in [0, 2)
    const lf mirror = r2 > 1.0f ? 2.0f - r2 : r2;
    const lf clamp = s < 0.0f ? LF(0.0f) : (s > 1.0f ? LF(1.0f) : s);
    const lf r = mode == TEX_WRAP_MIRROR ? mirror : (mode == TEX_WRAP_CLAMP ? clamp : repeat);
    return r >= 0.0f && r <= 1.0f ? r : LF(0.0f);  // (a non-finite s: NaN, which would index anywhere)
}

inline lv3 tex_texel(__global const float4* texels, li offset, li w, li x, li y) {
    return gather_f3(texels, offset + y * w + x);
}

// The texel of an offset x w x h image that holds (s, t) in [0, 1)^2.
inline lv3 tex_nearest(__global const float4* texels, li offset, li w, li h, lf s, lf t) {
    li x = lf_to_li(s * li_to_lf(w)), y = lf_to_li((1.0f - t) * li_to_lf(h));
    x = x >= w ? w - 1 : (x < 0 ? LI(0) : x);
    y = y >= h ? h - 1 : (y < 0 ? LI(0) : y);
    return tex_texel(texels, offset, w, x, y);
}

// The bilinear blend of the four texel centres around (s, t) in [0, 1]^2, the edges by
// the wrap modes mu, mv.
inline lv3 tex_bilinear(__global const float4* texels, li offset, li w, li h, lf s, lf t, li mu, li mv) {
    // texel space: x right from the left edge, y down from the top (v = 1)
    const lf px = s * li_to_lf(w) - 0.5f, py = (1.0f - t) * li_to_lf(h) - 0.5f;
    const lf fx0 = lf_floor(px), fy0 = lf_floor(py);
    const lf wx = px - fx0, wy = py - fy0;
    const li ix = lf_to_li(fx0), iy = lf_to_li(fy0);
    const li x0 = tex_index(ix, w, mu), y0 = tex_index(iy, h, mv);
    const li x1 = tex_index(ix + 1, w, mu), y1 = tex_index(iy + 1, h, mv);
    const lv3 c00 = tex_texel(texels, offset, w, x0, y0), c10 = tex_texel(texels, offset, w, x1, y0);
    const lv3 c01 = tex_texel(texels, offset, w, x0, y1), c11 = tex_texel(texels, offset, w, x1, y1);
    const lv3 top = v3_add(v3_scale(c00, 1.0f - wx), v3_scale(c10, wx));
    const lv3 bottom = v3_add(v3_scale(c01, 1.0f - wx), v3_scale(c11, wx));
    return v3_add(v3_scale(top, 1.0f - wy), v3_scale(bottom, wy));
}

inline lv3 tex_level_bilinear(__global const float4* texels, __global const float4* levels, li level, lf s, lf t, li mu,
                              li mv) {
    const lv4 l = gather_f4(levels, level);
    return tex_bilinear(texels, lf_as_li(l.x), lf_as_li(l.y), lf_as_li(l.z), s, t, mu, mv);
}

// The RGB of texture `tex` (valid in every lane) at (u, v), for a footprint `width`
// (u, v) units wide (0: level 0).
inline lv3 texture_eval(__global const float4* texels, __global const float4* info, __global const float4* levels,
                        li tex, lv2 uv, lf width) {
    const lv4 a = gather_f4(info, TEX_REC_FLOAT4S * tex);                       // offset width height flags
    const lv4 b = gather_f4(info, TEX_REC_FLOAT4S * tex + TEX_REC_SCALE / 4);      // scale first_level
    const lv4 o = gather_f4(info, TEX_REC_FLOAT4S * tex + TEX_REC_UV_OFFSET / 4);  // uv offset
    const li offset = lf_as_li(a.x), w = lf_as_li(a.y), h = lf_as_li(a.z), flags = lf_as_li(a.w);
    const li mu = (flags >> TEX_WRAP_U_SHIFT) & TEX_WRAP_MASK, mv = (flags >> TEX_WRAP_V_SHIFT) & TEX_WRAP_MASK;
    const lf su = uv.x * b.x + o.x, sv = uv.y * b.y + o.y;
    const lf s = tex_wrap_coord(su, mu), t = tex_wrap_coord(sv, mv);
    // Past a clamped edge the texture is its edge texels, constant across the edge; a coarser mip level's
    // edge texel averages texels inside, which is not (bench/scene_fuzz.py: a clamped ramp 0.4-0.8 % darker
    // than Mitsuba's point lookups). Such lookups read level 0, the clamped texture's own value there.
    const li clamped = ((mu == TEX_WRAP_CLAMP) & ((su < 0.0f) | (su > 1.0f))) | ((mv == TEX_WRAP_CLAMP) & ((sv < 0.0f) | (sv > 1.0f)));
    const li nearest = (flags & TEX_FLAG_NEAREST) != 0;
    lv3 c = v3_splat(LF(0.0f));
    if (lany(nearest)) c = tex_nearest(texels, offset, w, h, s, t);
    const li smooth = !nearest;
    if (lany(smooth)) {
        // D = log2 of the footprint in level-0 texels, in [0, levels - 1]
        const li n_levels = (flags >> TEX_LEVELS_SHIFT) & TEX_LEVELS_MASK;
        const lf texels_wide = width * lf_sqrt(li_to_lf(w * h) * lf_abs(b.x * b.y));
        lf D = ((texels_wide > 1.0f) & !clamped) ? lf_log2(texels_wide) : LF(0.0f);
        const lf top = li_to_lf(n_levels - 1);
        D = D < top ? D : top;
        D = D >= 0.0f ? D : LF(0.0f);  // (NaN: a level outside the mip chain)
        const li l0 = lf_to_li(D);
        const lf f = D - li_to_lf(l0);
        const li first = lf_as_li(b.z);
        lv3 cs = tex_level_bilinear(texels, levels, first + l0, s, t, mu, mv);
        const li blend = smooth & (f > 0.0f);
        if (lany(blend)) {
            const lv3 c1 = tex_level_bilinear(texels, levels, first + (blend ? l0 + 1 : l0), s, t, mu, mv);
            cs = v3_add(v3_scale(cs, 1.0f - f), v3_scale(c1, f));
        }
        c = v3_sel(smooth, cs, c);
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

// Disk (u, v) of the local point (x, y) (Mitsuba's disk): (r, phi / 2 pi), phi = atan2(y, x) in [0, 2 pi).
inline lv2 disk_uv(lv2 xy) {
    const lf phi = tex_atan2(xy.y, xy.x) * (1.0f / (2.0f * 3.14159265f));
    return v2(lf_sqrt(xy.x * xy.x + xy.y * xy.y), phi < 0.0f ? phi + 1.0f : phi);
}

#endif
