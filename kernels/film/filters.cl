// Reconstruction filters, in pixel units, separable: f(x, y) = f1(x) f1(y).
// The same definitions, integrals and defaults are documented in
// service/scene/film.py; tests/test_filters.py integrates these very functions.
//   0 box       f1 = 1 on [-r, r)
//   1 tent      f1 = 1 - |x|/r
//   2 gaussian  f1 = max(0, exp(-x^2/(2 s^2)) - exp(-r^2/(2 s^2)))       p0 = -1/(2 s^2),
//               p1 = exp(-r^2/(2 s^2)) (both precomputed by the host: filter_params)
//   3 mitchell  f1 = M_{B,C}(2x/r), the Mitchell-Netravali cubic on [-2,2] p0 = B, p1 = C
#ifndef FILM_FILTERS_CL
#define FILM_FILTERS_CL

#define FILTER_BOX 0
#define FILTER_TENT 1
#define FILTER_GAUSSIAN 2
#define FILTER_MITCHELL 3

inline float mitchell1(float x, float B, float C) {
    x = fabs(x);
    if (x < 1.0f)
        return ((12.0f - 9.0f * B - 6.0f * C) * x * x * x + (-18.0f + 12.0f * B + 6.0f * C) * x * x + (6.0f - 2.0f * B)) * (1.0f / 6.0f);
    if (x < 2.0f)
        return ((-B - 6.0f * C) * x * x * x + (6.0f * B + 30.0f * C) * x * x + (-12.0f * B - 48.0f * C) * x + (8.0f * B + 24.0f * C)) * (1.0f / 6.0f);
    return 0.0f;
}

// One axis of the filter; the support is the half-open [-r, r) so that box
// filters of radius 1/2 partition the film exactly.
inline float filter1(int type, float r, float p0, float p1, float x) {
    if (x < -r || x >= r) return 0.0f;
    switch (type) {
        case FILTER_BOX: return 1.0f;
        case FILTER_TENT: return fmax(0.0f, 1.0f - fabs(x) / r);
        case FILTER_GAUSSIAN: return fmax(0.0f, native_exp(p0 * x * x) - p1);
        case FILTER_MITCHELL: return mitchell1(2.0f * x / r, p0, p1);
    }
    return 0.0f;
}

#endif
