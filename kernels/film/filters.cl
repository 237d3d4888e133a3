// Reconstruction filters, in pixel units, separable: f(x, y) = f1(x) f1(y).
// The same definitions, integrals and defaults are documented in
// service/scene/film.py; tests/test_filters.py integrates these very functions.
//   0 box       f1 = 1 on [-r, r)
//   1 tent      f1 = 1 - |x|/r
//   2 gaussian  f1 = max(0, exp(-x^2/(2 s^2)) - exp(-r^2/(2 s^2)))       p0 = -1/(2 s^2),
//               p1 = exp(-r^2/(2 s^2)) (both precomputed by the host: worker/film.py filter_params)
//   3 mitchell  f1 = M_{B,C}(2x/r), the Mitchell-Netravali cubic on [-2,2] p0 = B, p1 = C
//   4 lanczos   f1 = sinc(x) sinc(x/r), sinc(t) = sin(pi t)/(pi t)    (Mitsuba's lanczos, r = its lobes)
// One text, two types: filter1 takes a float or a float8 (eight positions at once,
// film/splat.cl's per-sample weight rows); the scalar one is the one tested, the float8
// one differs only in its exp (filter_exp8, inline: within float rounding of the scalar).
#ifndef FILM_FILTERS_CL
#define FILM_FILTERS_CL

#include "core/math.cl"

// FILTER_BOX, FILTER_TENT, FILTER_GAUSSIAN, FILTER_MITCHELL, FILTER_LANCZOS: kernels/layout/film.py.

#define FILTER_DEFS(T, IT, ABS, EXP)                                                                     \
    inline __attribute__((overloadable)) T mitchell1(T x, float B, float C) {                          \
        x = ABS(x);                                                                                    \
        const T near = ((12.0f - 9.0f * B - 6.0f * C) * x * x * x + (-18.0f + 12.0f * B + 6.0f * C) * x * x + \
                        (6.0f - 2.0f * B)) * (1.0f / 6.0f);                                            \
        const T far = ((-B - 6.0f * C) * x * x * x + (6.0f * B + 30.0f * C) * x * x +                  \
                       (-12.0f * B - 48.0f * C) * x + (8.0f * B + 24.0f * C)) * (1.0f / 6.0f);         \
        return x < 1.0f ? near : (x < 2.0f ? far : (T)(0.0f));                                         \
    }                                                                                                  \
    /* sinc(x) sinc(x/r); 1 within 1e-4 of 0, where the quotient is 0/0 (and within float rounding 1) */ \
    inline __attribute__((overloadable)) T lanczos1(T x, float r) {                                    \
        const T a = ABS(x);                                                                            \
        const T px = 3.14159265358979f * a;                                                            \
        const T q = px / r;                                                                            \
        const T s = (sin(px) * sin(q)) / (px * q);                                                     \
        return a < 1e-4f ? (T)(1.0f) : s;                                                              \
    }                                                                                                  \
    /* One axis of the filter; the support is the half-open [-r, r) so that box */                     \
    /* filters of radius 1/2 partition the film exactly. */                                            \
    inline __attribute__((overloadable)) T filter1(int type, float r, float p0, float p1, T x) {      \
        T f = (T)(0.0f);                                                                               \
        switch (type) {                                                                                \
            case FILTER_BOX: f = (T)(1.0f); break;                                                     \
            case FILTER_TENT: { T t = 1.0f - ABS(x) / r; f = t > 0.0f ? t : (T)(0.0f); break; }        \
            case FILTER_GAUSSIAN: { T g = EXP(p0 * x * x) - p1; f = g > 0.0f ? g : (T)(0.0f); break; } \
            case FILTER_MITCHELL: f = mitchell1(2.0f * x / r, p0, p1); break;                          \
            case FILTER_LANCZOS: f = lanczos1(x, r); break;                                            \
        }                                                                                              \
        return (x < -r || x >= r) ? (T)(0.0f) : f;                                                     \
    }

inline float filter_abs1(float x) { return __builtin_fabsf(x); }
inline float8 filter_abs8(float8 x) { return as_float8(as_int8(x) & (int8)(0x7FFFFFFF)); }

// exp of eight arguments x <= 0, inline (splat_table's weight rows). PoCL's native_exp is a
// call into its builtin library, which also makes the caller save its registers around it.
// Cephes' expf: x = n ln2 + r with ln2 in two parts, a degree-7 polynomial in r and 2^n
// put into the exponent bits; within about 1 ulp of exp, as native_exp is. n is rounded
// by the 1.5 * 2^23 shift (the programs are built without fast math, so it is not folded
// away; rint would be another library call). Below -87.3 (under FLT_MIN) it returns 0.
inline float8 filter_exp8(float8 x) {
    const float8 xc = x < -87.0f ? (float8)(-87.0f) : x;
    const float8 n = (xc * 1.44269504088896341f + 12582912.0f) - 12582912.0f;
    float8 r = xc - n * 0.693359375f;
    r = r - n * -2.12194440e-4f;
    float8 p = (float8)(1.9875691500e-4f);
    p = p * r + 1.3981999507e-3f;
    p = p * r + 8.3334519073e-3f;
    p = p * r + 4.1665795894e-2f;
    p = p * r + 1.6666665459e-1f;
    p = p * r + 5.0000001201e-1f;
    p = p * (r * r) + r + 1.0f;
    const float8 e = p * as_float8((convert_int8(n) + 127) << 23);
    return x < -87.3f ? (float8)(0.0f) : e;
}

FILTER_DEFS(float, int, filter_abs1, native_exp)
FILTER_DEFS(float8, int8, filter_abs8, filter_exp8)

#endif
