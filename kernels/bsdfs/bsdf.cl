// The BSDF interface every material implements, in the local shading frame
// (normal = +z). The integrator orients the frame so that wo.z > 0.
//
//   eval(wo, wi)  -> f(wo, wi) * |cos theta_i|       (zero for delta lobes)
//   pdf(wo, wi)   -> solid-angle density of sample() (zero for delta lobes)
//   sample(wo, u) -> wi, weight = f |cos| / pdf, pdf, delta flag
//
// A material record is four float4 written by worker/scene_compile.py:
//   m[0] = (type, flags, p0, p1)   flags bit 0: two-sided
//   m[1], m[2], m[3] = RGB parameters (see each material's file)
#ifndef BSDFS_BSDF_CL
#define BSDFS_BSDF_CL

#include "core/math.cl"
#include "sampling/warp.cl"

#define MAT_DIFFUSE     0
#define MAT_BLINN_PHONG 1
#define MAT_MIRROR      2
#define MAT_CONDUCTOR   3
#define MAT_DIELECTRIC  4

#define MAT_FLAG_TWO_SIDED 1

typedef struct {
    int type;
    int flags;
    float p0;     // exponent (blinn_phong), ior (dielectric)
    float p1;
    float3 c0;    // reflectance / kd / eta / tint
    float3 c1;    // ks / k
    float3 c2;    // tint (conductor)
} Material;

inline Material material_load(__global const float4* mats, int index) {
    float4 h = mats[4 * index + 0];
    Material m;
    m.type = (int)h.x;
    m.flags = (int)h.y;
    m.p0 = h.z;
    m.p1 = h.w;
    m.c0 = mats[4 * index + 1].xyz;
    m.c1 = mats[4 * index + 2].xyz;
    m.c2 = mats[4 * index + 3].xyz;
    return m;
}

typedef struct {
    float3 wi;
    float3 weight;   // f * |cos theta_i| / pdf  (for delta lobes: the lobe's throughput)
    float pdf;       // solid-angle pdf; for delta lobes the discrete probability of the lobe
    int delta;       // 1: a delta (specular) lobe was sampled
    float eta;       // relative index crossed (1 unless refracted): throughput scale for RR
} BsdfSample;

inline int material_is_delta(const Material* m) {
    return m->type == MAT_MIRROR || m->type == MAT_CONDUCTOR || m->type == MAT_DIELECTRIC;
}

inline float3 reflect_local(float3 wo) { return (float3)(-wo.x, -wo.y, wo.z); }

#include "bsdfs/fresnel.cl"
#include "bsdfs/diffuse.cl"
#include "bsdfs/blinn_phong.cl"
#include "bsdfs/conductor.cl"
#include "bsdfs/dielectric.cl"

inline float3 bsdf_eval(const Material* m, float3 wo, float3 wi) {
    if (m->type == MAT_DIFFUSE) return diffuse_eval(m, wo, wi);
    if (m->type == MAT_BLINN_PHONG) return blinn_phong_eval(m, wo, wi);
    return (float3)(0.0f);
}

inline float bsdf_pdf(const Material* m, float3 wo, float3 wi) {
    if (m->type == MAT_DIFFUSE) return diffuse_pdf(m, wo, wi);
    if (m->type == MAT_BLINN_PHONG) return blinn_phong_pdf(m, wo, wi);
    return 0.0f;
}

// eta_rel: n_t / n_i across the surface along -wo (dielectric only).
inline int bsdf_sample(const Material* m, float3 wo, float u_lobe, float2 u, float eta_rel, BsdfSample* s) {
    s->delta = 0;
    s->eta = 1.0f;
    switch (m->type) {
        case MAT_DIFFUSE: return diffuse_sample(m, wo, u, s);
        case MAT_BLINN_PHONG: return blinn_phong_sample(m, wo, u_lobe, u, s);
        case MAT_MIRROR: return mirror_sample(m, wo, s);
        case MAT_CONDUCTOR: return conductor_sample(m, wo, s);
        case MAT_DIELECTRIC: return dielectric_sample(m, wo, u_lobe, eta_rel, s);
    }
    return 0;
}

// The reflectance an AOV reports for a material (the first-hit "albedo").
inline float3 material_albedo(const Material* m) {
    if (m->type == MAT_BLINN_PHONG) return m->c0 + m->c1;
    if (m->type == MAT_CONDUCTOR) return m->c2;
    return m->c0;
}

#endif
