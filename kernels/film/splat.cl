// Filtered reconstruction of one tile pass: every region pixel gathers the
// samples of the tile whose filter footprint covers its centre.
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
