// Alpha masks (cut-outs: leaves, fences): the geometry core's queries skip a hit
// where the primitive's opacity texture is below its cutoff, and go on past it.
// Compiled only into programs built with -DGEOM_ALPHA_MASKS (scenes with a
// material that has an `opacity` texture): every other program is the plain core.
//
// The masks buffer (kernels/layout/alpha_masks.py; worker/alpha_masks.py packs it):
// ALPHA_PRIM per triangle, then per sphere; ALPHA_IMAGE per opacity image; texels.
// The opacity is the bilinear blend of level 0 (wrapping, as the shading textures
// repeat; or the nearest texel, for a nearest-filtered texture), at the hit's (u, v): the vertices' blend for triangles, the sphere's
// parametrisation (textures/texture_lookup.cl: sphere_uv) for spheres.
//
// A query that meets a cut-out surface starts again just past it (from the hit,
// along the same direction), at most ALPHA_MAX_LAYERS times: a ray through more cut-out
// layers than that is taken to pass (a miss, unoccluded). Scalar (one ray).
#ifndef GEOMETRY_ALPHA_MASK_CL
#define GEOMETRY_ALPHA_MASK_CL

#define ALPHA_MAX_LAYERS 32

inline float alpha_texel(__global const float* masks, int offset, int w, int x, int y) { return masks[offset + y * w + x]; }

inline int alpha_wrap(int i, int n) { return i < 0 ? i + n : (i >= n ? i - n : i); }

// The opacity of image `img` at (u, v).
inline float alpha_opacity(__global const float* masks, int n_prims, int img, float u, float v) {
    __global const float* rec = masks + n_prims * ALPHA_PRIM_WORDS + img * ALPHA_IMAGE_WORDS;
    const int offset = as_int(rec[ALPHA_IMAGE_OFFSET]), w = as_int(rec[ALPHA_IMAGE_WIDTH]), h = as_int(rec[ALPHA_IMAGE_HEIGHT]);
    float s = u * rec[ALPHA_IMAGE_SCALE], t = v * rec[ALPHA_IMAGE_SCALE + 1];
    s -= floor(s);
    t -= floor(t);
    // a non-finite (u, v) (a mesh's uvs of 1e300 are inf in float32) made s NaN, cast to any int: a read
    // outside the masks buffer, a segfault of the worker. NaN to 0; the indices below stay in the image.
    s = s >= 0.0f && s <= 1.0f ? s : 0.0f;
    t = t >= 0.0f && t <= 1.0f ? t : 0.0f;
    if (as_int(rec[ALPHA_IMAGE_FLAGS]) & 1) {  // nearest
        const int x = clamp((int)(s * (float)w), 0, w - 1), y = clamp((int)((1.0f - t) * (float)h), 0, h - 1);
        return alpha_texel(masks, offset, w, x, y);
    }
    const float px = s * (float)w - 0.5f, py = (1.0f - t) * (float)h - 0.5f;  // row 0: v = 1
    const float fx = floor(px), fy = floor(py);
    const float wx = px - fx, wy = py - fy;
    const int x0 = clamp(alpha_wrap((int)fx, w), 0, w - 1), y0 = clamp(alpha_wrap((int)fy, h), 0, h - 1);
    const int x1 = alpha_wrap(x0 + 1, w), y1 = alpha_wrap(y0 + 1, h);
    const float top = alpha_texel(masks, offset, w, x0, y0) * (1.0f - wx) + alpha_texel(masks, offset, w, x1, y0) * wx;
    const float bottom = alpha_texel(masks, offset, w, x0, y1) * (1.0f - wx) + alpha_texel(masks, offset, w, x1, y1) * wx;
    return top * (1.0f - wy) + bottom * wy;
}

// Whether the hit (prim, barycentrics u v, point p) is cut out.
inline bool alpha_cut(__global const float* masks, int n_triangles, int n_spheres, int prim, float u, float v, float3 p) {
    const int row = prim >= 0 ? prim : n_triangles - prim - 1;
    __global const float* rec = masks + row * ALPHA_PRIM_WORDS;
    const int img = as_int(rec[ALPHA_PRIM_IMAGE]);
    if (img < 0) return false;
    float tu, tv;
    if (prim >= 0) {
        const float b0 = 1.0f - u - v;
        tu = b0 * rec[0] + u * rec[2] + v * rec[4];
        tv = b0 * rec[1] + u * rec[3] + v * rec[5];
    } else {
        const float3 n = (p - (float3)(rec[0], rec[1], rec[2])) / rec[3];
        tu = 0.5f + atan2(n.x, n.z) * (1.0f / (2.0f * M_PI_F));
        tv = acos(clamp(-n.y, -1.0f, 1.0f)) * (1.0f / M_PI_F);
    }
    return alpha_opacity(masks, n_triangles + n_spheres, img, tu, tv) < rec[ALPHA_PRIM_CUTOFF];
}

// The ray parameter just past a hit at t along o + t d (the origin offset of scene_data.cl's
// offset_origin, over |d|): where a query that skips the hit starts again.
inline float alpha_step(float3 o, float3 d, float t) {
    const float3 p = o + d * t;
    const float m = fmax(fabs(p.x), fmax(fabs(p.y), fabs(p.z)));
    return t + 2.0e-5f * (1.0f + m) / sqrt(dot(d, d));
}

#endif
