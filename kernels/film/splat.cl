// Filtered reconstruction of a tile's samples into its region's pixel sums.
//
// Filters of margin m = ceil(r) <= SPLAT_TABLE_MAX_MARGIN (every default, and
// the Cornell box's Gaussian of radius 2) take the table path:
//   splat_table    one work-item per tile pixel q accumulates, over q's own
//                  samples of a pass, the (2m+1)^2 products f1(dx) f1(dy) (L, coverage, 1)
//                  that q's samples give the pixels around it: per sample one
//                  float8 row of column weights, times each row weight, into
//                  (2m+1) x 5 float8 sums (SIMD within the work-item, whose
//                  sample loop PoCL would not vectorise across work-items).
//                  The tables stay on the device across the tile's passes.
//   splat_resolve  once per tile, every region pixel adds the table entries that
//                  the tile pixels within m of it hold for it.
// Both visit samples and pixels in a fixed order: the sums are deterministic.
// Larger filters take the gather path below.
//
// A tile's samples lie in its own pixels; its region is the tile plus the
// filter margin m = ceil(r). Gathering (instead of scattering with atomics,
// which OpenCL 1.2 lacks for floats) visits, for region pixel p, only the
// source pixels q with |q - p| <= m, in a fixed order: the sums are
// deterministic. The AOVs are plain sums over a pixel's own samples.
//
// The filter is separable and a sample only reaches the 2m+1 columns and rows
// around its own pixel, so `filter_weights` first evaluates, per sample, its
// 2m+1 column weights and 2m+1 row weights; the gather then multiplies two of
// them instead of evaluating the filter for every (pixel, sample) pair.
#include "film/filters.cl"

__kernel void filter_weights(
    int tile_x0, int tile_y0, int tile_w, int tile_h, int n_samples, int margin,
    int filter_type, float filter_r, float filter_p0, float filter_p1,
    __global const float2* restrict film,
    __global float* restrict weights)      // per sample: 2m+1 column weights, then 2m+1 row weights
{
    int i = get_global_id(0);
    int tile_pixels = tile_w * tile_h;
    if (i >= tile_pixels * n_samples) return;
    int q = i % tile_pixels;
    float qx = (float)(tile_x0 + q % tile_w), qy = (float)(tile_y0 + q / tile_w);
    float2 f = film[i];
    int span = 2 * margin + 1;
    __global float* w = weights + (size_t)i * 2 * span;
    for (int k = 0; k < span; ++k) {
        float o = (float)(k - margin) + 0.5f;   // centre of the pixel k - m away, relative to q
        w[k] = filter1(filter_type, filter_r, filter_p0, filter_p1, f.x - (qx + o));
        w[span + k] = filter1(filter_type, filter_r, filter_p0, filter_p1, f.y - (qy + o));
    }
}

__kernel void splat_gather(
    int tile_x0, int tile_y0, int tile_w, int tile_h,
    int region_x0, int region_y0, int region_w, int region_h,
    int n_samples, int margin,
    __global const float4* restrict radiance,
    __global const float* restrict weights,
    __global const float4* restrict aov0,
    __global const float4* restrict aov1,
    __global float4* restrict sum_wl,      // per region pixel, accumulated across passes
    __global float* restrict sum_w,
    __global float4* restrict aov_sum0,    // per tile pixel: depth, normal
    __global float4* restrict aov_sum1)    // per tile pixel: albedo, count
{
    int gid = get_global_id(0);
    if (gid >= region_w * region_h) return;
    int rx = region_x0 + gid % region_w;
    int ry = region_y0 + gid / region_w;
    int tile_pixels = tile_w * tile_h;
    int span = 2 * margin + 1;

    int qx0 = max(tile_x0, rx - margin), qx1 = min(tile_x0 + tile_w - 1, rx + margin);
    int qy0 = max(tile_y0, ry - margin), qy1 = min(tile_y0 + tile_h - 1, ry + margin);
    float4 acc = (float4)(0.0f);
    float accw = 0.0f;
    for (int qy = qy0; qy <= qy1; ++qy) {
        int oy = span + (ry - qy) + margin;        // row weight index of this pixel for samples of q
        for (int qx = qx0; qx <= qx1; ++qx) {
            int ox = (rx - qx) + margin;
            int q = (qy - tile_y0) * tile_w + (qx - tile_x0);
            for (int s = 0; s < n_samples; ++s) {
                int i = s * tile_pixels + q;
                __global const float* w = weights + (size_t)i * 2 * span;
                float wi = w[ox] * w[oy];
                acc += wi * radiance[i];
                accw += wi;
            }
        }
    }
    sum_wl[gid] += acc;
    sum_w[gid] += accw;

    // AOVs of the pixel's own samples (only pixels of the tile have any).
    int tx = rx - tile_x0, ty = ry - tile_y0;
    if (tx >= 0 && ty >= 0 && tx < tile_w && ty < tile_h) {
        int q = ty * tile_w + tx;
        float4 a0 = (float4)(0.0f), a1 = (float4)(0.0f);
        for (int s = 0; s < n_samples; ++s) {
            a0 += aov0[s * tile_pixels + q];
            a1 += aov1[s * tile_pixels + q];
        }
        a1.w = (float)n_samples;
        aov_sum0[q] += a0;
        aov_sum1[q] += a1;
    }
}

// SPLAT_TABLE_MAX_MARGIN and SPLAT_CHANNELS (r, g, b, coverage, weight): kernels/layout/film.py.
// The host builds the program for one filter margin (#define SPLAT_MARGIN m).
#ifndef SPLAT_MARGIN
#define SPLAT_MARGIN SPLAT_TABLE_MAX_MARGIN
#endif
#define SPLAT_SPAN (2 * SPLAT_MARGIN + 1)
// ... and for one filter type (#define SPLAT_FILTER t): no switch per evaluation.
#ifndef SPLAT_FILTER
#define SPLAT_FILTER filter_type
#endif

// margin must be SPLAT_MARGIN.
// table: per tile pixel, (2m+1) rows x SPLAT_CHANNELS float8 (entry k of row j:
// the pixel (qx + k - m, qy + j - m)); accumulated across passes, written (not
// added to) by the first pass of a tile (accumulate = 0), as are the AOV sums.
//
// The samples go in blocks of SPLAT_BLOCK: first each sample's column weights (one
// float8), row weights and radiance into private arrays, then row by row the block's
// products into that row's SPLAT_CHANNELS float8 sums. One row's sums (5 registers)
// stay in registers over the block; all rows' sums at once (25-30 float8) would not fit
// the 16 AVX registers and were spilled and reloaded for every sample. Every table entry
// still sums its samples in sample order, with the same products: the same floats.
#define SPLAT_BLOCK 8
__kernel void splat_table(
    int tile_x0, int tile_y0, int tile_w, int tile_h, int n_samples, int margin, int accumulate,
    int filter_type, float filter_r, float filter_p0, float filter_p1,
    __global const float4* restrict radiance,
    __global const float2* restrict film,
    __global const float4* restrict aov0,
    __global const float4* restrict aov1,
    __global float8* restrict table,
    __global float4* restrict aov_sum0,    // per tile pixel: depth, normal
    __global float4* restrict aov_sum1)    // per tile pixel: albedo, count
{
    const int q = get_global_id(0);
    const int tile_pixels = tile_w * tile_h;
    if (q >= tile_pixels) return;
    const float qx = (float)(tile_x0 + q % tile_w), qy = (float)(tile_y0 + q / tile_w);
    // centres of the pixels k - m away, relative to q's corner; lanes past the span weigh 0
    const float8 k = (float8)(0.0f, 1.0f, 2.0f, 3.0f, 4.0f, 5.0f, 6.0f, 7.0f);
    const float8 centres = k - (float)margin + 0.5f;
    const int8 in_span = (int8)(0, 1, 2, 3, 4, 5, 6, 7) < (int8)(SPLAT_SPAN);
    const int span = SPLAT_SPAN;
    __global float8* t = table + (size_t)q * span * SPLAT_CHANNELS;
    float8 acc[SPLAT_SPAN * SPLAT_CHANNELS];
    for (int j = 0; j < span * SPLAT_CHANNELS; ++j) acc[j] = (float8)(0.0f);
    float4 a0 = (float4)(0.0f), a1 = (float4)(0.0f);
    float8 wxs[SPLAT_BLOCK];
    // (a union, not vstore8 into a float[8]: PoCL's vstore8 to private memory is a library call per sample)
    union { float8 v; float a[8]; } wys[SPLAT_BLOCK];
    float4 ls[SPLAT_BLOCK];
    for (int s0 = 0; s0 < n_samples; s0 += SPLAT_BLOCK) {
        const int nb = min(SPLAT_BLOCK, n_samples - s0);
        for (int b = 0; b < nb; ++b) {
            const int i = (s0 + b) * tile_pixels + q;
            const float2 f = film[i];
            ls[b] = radiance[i];
            const float8 wx = filter1(SPLAT_FILTER, filter_r, filter_p0, filter_p1, (float8)(f.x - qx) - centres);
            wxs[b] = in_span ? wx : (float8)(0.0f);
            const float8 wy = filter1(SPLAT_FILTER, filter_r, filter_p0, filter_p1, (float8)(f.y - qy) - centres);
            wys[b].v = in_span ? wy : (float8)(0.0f);
            a0 += aov0[i];
            a1 += aov1[i];
        }
        for (int j = 0; j < SPLAT_SPAN; ++j) {
            float8 sr = acc[j * SPLAT_CHANNELS + 0], sg = acc[j * SPLAT_CHANNELS + 1], sb = acc[j * SPLAT_CHANNELS + 2];
            float8 sc = acc[j * SPLAT_CHANNELS + 3], sw = acc[j * SPLAT_CHANNELS + 4];
            for (int b = 0; b < nb; ++b) {
                const float8 w = wxs[b] * (float8)(wys[b].a[j]);
                const float4 L = ls[b];
                sr += w * L.x; sg += w * L.y; sb += w * L.z; sc += w * L.w; sw += w;
            }
            acc[j * SPLAT_CHANNELS + 0] = sr; acc[j * SPLAT_CHANNELS + 1] = sg; acc[j * SPLAT_CHANNELS + 2] = sb;
            acc[j * SPLAT_CHANNELS + 3] = sc; acc[j * SPLAT_CHANNELS + 4] = sw;
        }
    }
    a1.w = (float)n_samples;
    if (accumulate) {
        for (int j = 0; j < span * SPLAT_CHANNELS; ++j) t[j] += acc[j];
        aov_sum0[q] += a0;
        aov_sum1[q] += a1;
    } else {
        for (int j = 0; j < span * SPLAT_CHANNELS; ++j) t[j] = acc[j];
        aov_sum0[q] = a0;
        aov_sum1[q] = a1;
    }
}

// sum_wl, sum_w of every region pixel from the tables of the tile pixels within m.
__kernel void splat_resolve(
    int tile_x0, int tile_y0, int tile_w, int tile_h,
    int region_x0, int region_y0, int region_w, int region_h, int margin,
    __global const float* restrict table,
    __global float4* restrict sum_wl,
    __global float* restrict sum_w)
{
    const int gid = get_global_id(0);
    if (gid >= region_w * region_h) return;
    const int rx = region_x0 + gid % region_w;
    const int ry = region_y0 + gid / region_w;
    const int span = 2 * margin + 1;
    const int qx0 = max(tile_x0, rx - margin), qx1 = min(tile_x0 + tile_w - 1, rx + margin);
    const int qy0 = max(tile_y0, ry - margin), qy1 = min(tile_y0 + tile_h - 1, ry + margin);
    float4 acc = (float4)(0.0f);
    float accw = 0.0f;
    for (int qy = qy0; qy <= qy1; ++qy) {
        const int j = ry - qy + margin;
        for (int qx = qx0; qx <= qx1; ++qx) {
            const int q = (qy - tile_y0) * tile_w + (qx - tile_x0);
            __global const float* e = table + ((size_t)q * span + j) * SPLAT_CHANNELS * 8 + (rx - qx + margin);
            acc += (float4)(e[0], e[8], e[16], e[24]);
            accw += e[32];
        }
    }
    sum_wl[gid] = acc;
    sum_w[gid] = accw;
}
