// Everything an integrator reads about the scene besides the intersection core:
// per-primitive shading data, materials, emitters and the light list. Written
// by worker/scene_compile.py; the layouts are documented there and here.
//
//   tri_verts   float4 x3 per triangle: world-space p0 p1 p2
//   tri_normals float4 x3 per triangle: shading normals (w = 1) or none (w = 0)
//   tri_info    int4 per triangle: (material, light or -1, emission or -1, flags)
//   spheres     float4 per sphere: (center, radius)
//   sphere_info int4 per sphere: (material, light or -1, emission or -1, flags)
//   emissions   float4 per emitting shape: radiance rgb
//   lights      float4 x3 per light: (type, index, flags, pmf), (rgb, area), (position, 0)
//   light_cdf   float per light: inclusive cumulative selection probability
// flags: bit 0 emission two-sided, bit 1 normals flipped (spheres)
#ifndef INTEGRATORS_SCENE_DATA_CL
#define INTEGRATORS_SCENE_DATA_CL

#include "geometry/scene_intersect.cl"
#include "bsdfs/bsdf.cl"

#define PRIM_FLAG_EMIT_TWO_SIDED 1
#define PRIM_FLAG_FLIPPED 2

typedef struct {
    __global const float4* tri_verts;
    __global const float4* tri_normals;
    __global const int4* tri_info;
    __global const float4* spheres;
    __global const int4* sphere_info;
    __global const float4* materials;
    __global const float4* emissions;
    __global const float4* lights;
    __global const float* light_cdf;
    int n_lights;
    int env_light;
} SceneData;

#define SCENE_DATA_PARAMS                                                         \
    __global const float4* restrict sd_tri_verts,                                \
    __global const float4* restrict sd_tri_normals,                              \
    __global const int4* restrict sd_tri_info,                                   \
    __global const float4* restrict sd_spheres,                                  \
    __global const int4* restrict sd_sphere_info,                                \
    __global const float4* restrict sd_materials,                                \
    __global const float4* restrict sd_emissions,                                \
    __global const float4* restrict sd_lights,                                   \
    __global const float* restrict sd_light_cdf,                                 \
    int sd_n_lights, int sd_env_light

#define SCENE_DATA_INIT(sd)                                                       \
    SceneData sd;                                                                 \
    sd.tri_verts = sd_tri_verts; sd.tri_normals = sd_tri_normals;                 \
    sd.tri_info = sd_tri_info; sd.spheres = sd_spheres;                           \
    sd.sphere_info = sd_sphere_info; sd.materials = sd_materials;                 \
    sd.emissions = sd_emissions; sd.lights = sd_lights;                           \
    sd.light_cdf = sd_light_cdf; sd.n_lights = sd_n_lights;                       \
    sd.env_light = sd_env_light

// A surface point seen by a ray.
typedef struct {
    float3 p;      // position
    float3 ng;     // geometric normal (the emitting / front side)
    float3 ns;     // shading normal, same hemisphere as ng
    int material;
    int light;     // index in the light list, or -1
    int emission;  // index in emissions, or -1
    int flags;
} Surface;

inline Surface surface_at(const SceneData* sd, const Ray* ray, const Hit* hit) {
    Surface s;
    int4 info;
    if (HIT_IS_SPHERE(*hit)) {
        int i = HIT_SPHERE_INDEX(*hit);
        float4 sph = sd->spheres[i];
        info = sd->sphere_info[i];
        float3 p = ray->o + hit->t * ray->d;
        float3 n = normalize(p - sph.xyz);
        s.p = sph.xyz + sph.w * n;  // re-project: removes the error of o + t d
        if (info.w & PRIM_FLAG_FLIPPED) n = -n;
        s.ng = n;
        s.ns = n;
    } else {
        int i = hit->prim;
        float3 p0 = sd->tri_verts[3 * i + 0].xyz;
        float3 p1 = sd->tri_verts[3 * i + 1].xyz;
        float3 p2 = sd->tri_verts[3 * i + 2].xyz;
        float b0 = 1.0f - hit->u - hit->v;
        s.p = b0 * p0 + hit->u * p1 + hit->v * p2;  // barycentric: more precise than o + t d
        s.ng = normalize(cross(p1 - p0, p2 - p0));
        float4 n0 = sd->tri_normals[3 * i + 0];
        if (n0.w > 0.0f) {
            float3 n = b0 * n0.xyz + hit->u * sd->tri_normals[3 * i + 1].xyz + hit->v * sd->tri_normals[3 * i + 2].xyz;
            float len = length(n);
            s.ns = len > 1e-12f ? n / len : s.ng;
            if (dot(s.ns, s.ng) < 0.0f) s.ns = -s.ns;
        } else {
            s.ns = s.ng;
        }
        info = sd->tri_info[i];
    }
    s.material = info.x;
    s.light = info.y;
    s.emission = info.z;
    s.flags = info.w;
    return s;
}

// Radiance leaving an emitting surface toward w (unit, pointing away from it).
inline float3 surface_emission(const SceneData* sd, const Surface* s, float3 w) {
    if (s->emission < 0) return (float3)(0.0f);
    if (dot(s->ng, w) <= 0.0f && !(s->flags & PRIM_FLAG_EMIT_TWO_SIDED)) return (float3)(0.0f);
    return sd->emissions[s->emission].xyz;
}

// Offset a ray origin off the surface along the geometric normal, to the side of w.
inline float3 offset_origin(float3 p, float3 ng, float3 w) {
    float eps = 2.0e-5f * (1.0f + max3(fabs(p)));
    return p + (dot(w, ng) >= 0.0f ? eps : -eps) * ng;
}

#endif
