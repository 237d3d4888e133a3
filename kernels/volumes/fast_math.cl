// Inline ln, exp and 1 - e^z for the ray marcher's per-step opacity correction.
//
// PoCL's expm1/log1p/exp2/log2 are out-of-line library calls: with them the
// correction took half of a step (measured here: 15-20 vs 31-36 Msteps/s).
// These are short polynomials on the IEEE exponent/mantissa split, accurate to
// a few float ulps on the ranges used (checked in tests/test_volume_kernels.py):
//   vol_ln(x)        x > 0 normal: atanh series of the mantissa in [sqrt(1/2), sqrt(2))
//   vol_ln_1m(a)     ln(1 - a), 0 <= a < 1, without cancellation for small a
//   vol_exp(z)       z <= 0 (0 below -87): 2^n times a degree-7 Taylor polynomial of z - n ln 2
//   vol_one_minus_exp(z)  1 - e^z, z <= 0, without cancellation for small |z|
#ifndef VOLUMES_FAST_MATH_CL
#define VOLUMES_FAST_MATH_CL

// 2 atanh(s) = ln((1 + s) / (1 - s)) for |s| <= 0.1716 (error below 1e-9 relative).
inline float vol_atanh2(float s) {
    float s2 = s * s;
    return s * (2.0f + s2 * (0.6666666667f + s2 * (0.4f + s2 * (0.2857142857f + s2 * 0.2222222222f))));
}

inline float vol_ln(float x) {
    int bits = as_int(x);
    int e = ((bits >> 23) & 0xff) - 127;
    float m = as_float((bits & 0x007fffff) | 0x3f800000);   // [1, 2)
    if (m > 1.41421356f) { m *= 0.5f; e += 1; }
    return vol_atanh2((m - 1.0f) / (m + 1.0f)) + (float)e * 0.6931471806f;
}

inline float vol_ln_1m(float a) {
    // 1 - a = (1 + s) / (1 - s) with s = -a / (2 - a); |s| <= 0.1716 for a <= 0.2929.
    return a < 0.29f ? vol_atanh2(-a / (2.0f - a)) : vol_ln(1.0f - a);
}

inline float vol_exp(float z) {
    if (z < -87.0f) return 0.0f;
    int n = (int)(z * 1.4426950409f - 0.5f);  // z <= 0: n = round(z / ln 2)
    // Cody-Waite: g = z - n ln 2 with ln 2 split in two (the high part exact in float), |g| <= 0.347.
    float g = (z - (float)n * 0.693145751953125f) - (float)n * 1.428606765330187e-06f;
    float p = 1.0f + g * (1.0f + g * (0.5f + g * (0.1666666667f + g * (0.04166666667f + g * (0.008333333333f
              + g * (0.001388888889f + g * 0.0001984126984f))))));
    return p * as_float((n + 127) << 23);
}

inline float vol_one_minus_exp(float z) {
    if (z > -0.5f) {
        // -(e^z - 1) by its Taylor series (error below 1e-9 for |z| < 1/2)
        float q = 1.0f + z * (0.125f);
        q = 1.0f + z * (1.0f / 7.0f) * q;
        q = 1.0f + z * (1.0f / 6.0f) * q;
        q = 1.0f + z * (0.2f) * q;
        q = 1.0f + z * (0.25f) * q;
        q = 1.0f + z * (1.0f / 3.0f) * q;
        q = 1.0f + z * (0.5f) * q;
        return -z * q;
    }
    return 1.0f - vol_exp(z);
}

// x^y for 0 < x <= 1, y >= 0.
inline float vol_pow01(float x, float y) { return vol_exp(y * vol_ln(x)); }

#endif
