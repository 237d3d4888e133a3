// The transfer function: density -> (linear rgb, opacity a per reference step).
//
// The host samples the piecewise-linear control points into n evenly spaced
// entries over [d0, d0 + (n - 1) / scale] (worker/integrators/volume.py);
// here the table is read with linear interpolation, clamped at both ends.
// opacity_correct turns the per-reference-step opacity a into that of a
// segment r reference steps long: 1 - (1 - a)^r (Beer-Lambert, step-size independent).
#ifndef VOLUMES_TRANSFER_FUNCTION_CL
#define VOLUMES_TRANSFER_FUNCTION_CL

#include "core/math.cl"
#include "volumes/fast_math.cl"

typedef struct {
    __global const float4* table;
    int n;
    float d0;       // density of entry 0
    float scale;    // entries per unit density: (n - 1) / (d_last - d0)
} TransferTable;

inline float4 transfer_lookup(const TransferTable* tf, float d) {
    float x = fmin(fmax((d - tf->d0) * tf->scale, 0.0f), (float)(tf->n - 1));
    int i = (int)x;
    if (i > tf->n - 2) i = tf->n - 2;
    float f = x - (float)i;
    float4 a = tf->table[i], b = tf->table[i + 1];
    return a + f * (b - a);
}

// 1 - (1 - a)^r = 1 - e^{r ln(1 - a)}, both parts free of cancellation for the small
// opacities of short steps.
inline float opacity_correct(float a, float r) {
    if (a <= 0.0f) return 0.0f;
    if (a >= 1.0f) return 1.0f;
    return vol_one_minus_exp(r * vol_ln_1m(a));
}

#endif
