// The error function and its inverse in float32, lane-generic (core/lanes.cl), for
// the Beckmann microfacet distribution (bsdfs/microfacet.cl). OpenCL has erf but no
// erfinv, and PoCL calls its builtins out of line; these two are inline and share
// their accuracy (measured against scipy on PoCL, tests/test_microfacet_beckmann.py):
//
//   lf_erf(x)     Abramowitz & Stegun 7.1.26: erf(x) = 1 - (a1 t + ... + a5 t^5) e^(-x^2),
//                 t = 1 / (1 + p |x|), odd in x. Absolute error 1.5e-7 (the formula's), 4.5e-7
//                 with float32 rounding; the relative error grows near 0 (about 4e-4 at x = 1e-3),
//                 which the Beckmann sampler does not mind: it uses erf only for its search
//                 interval and the Newton iteration's starting point.
//   lf_erfinv(x)  Giles 2010, "Approximating the erfinv function" (GPU Computing Gems, the
//                 single-precision version): a polynomial in w = -ln((1 - x)(1 + x)), one for
//                 w < 5 (|x| < 0.9966) and one in sqrt(w) beyond. Relative error 2.4e-7 on
//                 |x| <= 0.99999; |x| is held at or below 1 - 2^-24, so the result stays finite.
#ifndef CORE_ERF_CL
#define CORE_ERF_CL

#include "core/lanes.cl"

#define INV_SQRT_PI_F 0.56418958354775628695f

inline lf lf_exp(lf x) { return exp(x); }
inline lf lf_log(lf x) { return log(x); }

inline lf lf_erf(lf x) {
    lf ax = lf_abs(x);
    lf t = 1.0f / (1.0f + 0.3275911f * ax);
    lf poly = t * (0.254829592f + t * (-0.284496736f + t * (1.421413741f + t * (-1.453152027f + t * 1.061405429f))));
    lf y = 1.0f - poly * lf_exp(-ax * ax);
    return x < 0.0f ? -y : y;
}

inline lf lf_erfinv(lf x) {
    x = lf_min(lf_max(x, LF(-0.99999994f)), LF(0.99999994f));
    lf w = -lf_log((1.0f - x) * (1.0f + x));
    // the central branch (w < 5)
    lf c = w - 2.5f;
    lf p = 2.81022636e-08f;
    p = 3.43273939e-07f + p * c;
    p = -3.5233877e-06f + p * c;
    p = -4.39150654e-06f + p * c;
    p = 0.00021858087f + p * c;
    p = -0.00125372503f + p * c;
    p = -0.00417768164f + p * c;
    p = 0.246640727f + p * c;
    p = 1.50140941f + p * c;
    li tail = w >= 5.0f;
    if (lany(tail)) {  // |x| > 0.9966: rare, computed only when a lane needs it
        lf s = lf_sqrt(lf_max(w, LF(5.0f))) - 3.0f;
        lf q = -0.000200214257f;
        q = 0.000100950558f + q * s;
        q = 0.00134934322f + q * s;
        q = -0.00367342844f + q * s;
        q = 0.00573950773f + q * s;
        q = -0.0076224613f + q * s;
        q = 0.00943887047f + q * s;
        q = 1.00167406f + q * s;
        q = 2.83297682f + q * s;
        p = tail ? q : p;
    }
    return p * x;
}

#endif
