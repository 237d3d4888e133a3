// Light sampling for next-event estimation, and the matching densities for MIS.
//
// A light is picked with probability proportional to its power (the host's
// light_cdf), then:
//   triangle emitter  uniform point on the triangle (pdf 1/A), converted to solid angle
//   sphere emitter    uniform direction in the cone it subtends (pdf 1/(2 pi (1 - cos_max)));
//                     from inside the sphere, a uniform point on it
//   point light       its position (a delta light: no MIS)
//   environment       a uniform direction on the sphere (pdf 1/(4 pi))
// All pdfs returned here are solid-angle densities times the selection pmf.
#ifndef LIGHTS_LIGHT_CL
#define LIGHTS_LIGHT_CL

#include "integrators/scene_data.cl"
#include "sampling/warp.cl"

#define LIGHT_TRIANGLE 0
#define LIGHT_SPHERE 1
#define LIGHT_POINT 2
#define LIGHT_ENVIRONMENT 3

// Below sin^2(1.5 deg) the cone formulas lose precision in float: use the small-angle forms (as pbrt-v4).
#define SMALL_SIN2_F 0.00068523f

typedef struct {
    float3 wi;     // unit direction from the shading point to the light
    float dist;    // distance to the sampled point (RAY_TMAX_F for the environment)
    float3 Le;     // radiance (intensity / d^2 for a point light) arriving along -wi
    float pdf;     // solid-angle pdf times pmf (delta lights: the pmf)
    int delta;
} LightSample;

inline int light_select(const SceneData* sd, float u) {
    int lo = 0, hi = sd->n_lights - 1;
    while (lo < hi) {  // first index whose inclusive cdf exceeds u
        int mid = (lo + hi) >> 1;
        if (sd->light_cdf[mid] > u) hi = mid; else lo = mid + 1;
    }
    return lo;
}

inline float sphere_cone_pdf(float3 x, float4 sph) {
    float3 dc = sph.xyz - x;
    float d2 = dot(dc, dc);
    float sin2_max = sph.w * sph.w / d2;
    float one_minus_cos = sin2_max < SMALL_SIN2_F ? 0.5f * sin2_max : 1.0f - safe_sqrt(1.0f - sin2_max);
    return 1.0f / (TWO_PI_F * one_minus_cos);
}

// Solid-angle pdf (times pmf) of reaching emitter `light` at point p (normal n) from x.
inline float light_pdf_at(const SceneData* sd, int light, float3 x, float3 p, float3 n) {
    float4 h = sd->lights[3 * light + 0];
    int type = (int)h.x;
    float pmf = h.w;
    float3 d = p - x;
    float d2 = dot(d, d);
    float cosl = fabs(dot(n, d)) * rsqrt(d2);
    if (type == LIGHT_TRIANGLE) {
        float area = sd->lights[3 * light + 1].w;
        return cosl > 0.0f ? pmf * d2 / (area * cosl) : 0.0f;
    }
    if (type == LIGHT_SPHERE) {
        float4 sph = sd->spheres[(int)h.y];
        float3 dc = sph.xyz - x;
        if (dot(dc, dc) > sph.w * sph.w * 1.0001f) return pmf * sphere_cone_pdf(x, sph);
        float area = sd->lights[3 * light + 1].w;
        return cosl > 0.0f ? pmf * d2 / (area * cosl) : 0.0f;
    }
    return 0.0f;
}

inline float environment_pdf(const SceneData* sd) {
    if (sd->env_light < 0) return 0.0f;
    return sd->lights[3 * sd->env_light + 0].w * INV_4PI_F;
}

inline float3 environment_radiance(const SceneData* sd) {
    if (sd->env_light < 0) return (float3)(0.0f);
    return sd->lights[3 * sd->env_light + 1].xyz;
}

inline int light_sample(const SceneData* sd, float3 x, float u_sel, float2 u, LightSample* ls) {
    if (sd->n_lights == 0) return 0;
    int li = light_select(sd, u_sel);
    float4 h = sd->lights[3 * li + 0];
    float4 c = sd->lights[3 * li + 1];
    int type = (int)h.x;
    int flags = (int)h.z;
    float pmf = h.w;
    if (pmf <= 0.0f) return 0;
    ls->delta = 0;
    if (type == LIGHT_POINT) {
        float3 d = sd->lights[3 * li + 2].xyz - x;
        float d2 = dot(d, d);
        if (d2 <= 0.0f) return 0;
        ls->dist = sqrt(d2);
        ls->wi = d / ls->dist;
        ls->Le = c.xyz / d2;
        ls->pdf = pmf;
        ls->delta = 1;
        return 1;
    }
    if (type == LIGHT_ENVIRONMENT) {
        ls->wi = square_to_uniform_sphere(u);
        ls->dist = RAY_TMAX_F;
        ls->Le = c.xyz;
        ls->pdf = pmf * INV_4PI_F;
        return 1;
    }
    float3 p, n;
    float pdf;
    if (type == LIGHT_TRIANGLE) {
        int t = (int)h.y;
        float3 p0 = sd->tri_verts[3 * t + 0].xyz;
        float3 p1 = sd->tri_verts[3 * t + 1].xyz;
        float3 p2 = sd->tri_verts[3 * t + 2].xyz;
        float2 b = square_to_uniform_triangle(u);
        p = (1.0f - b.x - b.y) * p0 + b.x * p1 + b.y * p2;
        n = normalize(cross(p1 - p0, p2 - p0));
        float3 d = p - x;
        float d2 = dot(d, d);
        float cosl = fabs(dot(n, d)) * rsqrt(d2);
        if (cosl <= 0.0f) return 0;
        pdf = pmf * d2 / (c.w * cosl);
    } else {  // LIGHT_SPHERE
        float4 sph = sd->spheres[(int)h.y];
        float3 dc = sph.xyz - x;
        float dc2 = dot(dc, dc);
        float r = sph.w;
        if (dc2 > r * r * 1.0001f) {
            float sin2_max = r * r / dc2;
            float sin_max = sqrt(sin2_max);
            float cos_max = safe_sqrt(1.0f - sin2_max);
            float one_minus_cos = 1.0f - cos_max;
            float cos_t = (cos_max - 1.0f) * u.x + 1.0f;
            float sin2_t = 1.0f - cos_t * cos_t;
            if (sin2_max < SMALL_SIN2_F) {
                sin2_t = sin2_max * u.x;
                cos_t = sqrt(1.0f - sin2_t);
                one_minus_cos = 0.5f * sin2_max;
            }
            // Angle alpha at the sphere centre between -axis and the sampled point.
            float cos_a = sin2_t / sin_max + cos_t * safe_sqrt(1.0f - sin2_t / sin2_max);
            float sin_a = safe_sqrt(1.0f - cos_a * cos_a);
            float2 sc = sincos_2pi(u.y);
            float3 axis = dc * rsqrt(dc2);
            float3 t, bt;
            onb_from_normal(axis, &t, &bt);
            float3 w = to_world((float3)(sin_a * sc.y, sin_a * sc.x, cos_a), t, bt, axis);
            n = -w;
            p = sph.xyz + r * n;
            pdf = pmf / (TWO_PI_F * one_minus_cos);
        } else {
            n = square_to_uniform_sphere(u);
            p = sph.xyz + r * n;
            float3 d = p - x;
            float d2 = dot(d, d);
            float cosl = fabs(dot(n, d)) * rsqrt(d2);
            if (cosl <= 0.0f) return 0;
            pdf = pmf * d2 / (c.w * cosl);
        }
        if (flags & PRIM_FLAG_FLIPPED) n = -n;
    }
    float3 d = p - x;
    ls->dist = length(d);
    if (ls->dist <= 0.0f) return 0;
    ls->wi = d / ls->dist;
    // One-sided emitters radiate along their normal only.
    if (dot(n, -ls->wi) <= 0.0f && !(flags & PRIM_FLAG_EMIT_TWO_SIDED)) return 0;
    ls->Le = c.xyz;
    ls->pdf = pdf;
    return 1;
}

#endif
