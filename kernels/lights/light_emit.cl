// Emitting photons from the light list (the photon pass's starting points).
//
// A light is chosen by the selection pmf (the same alias table as next-event estimation), then
//   triangle emitter  uniform point, cosine-weighted direction about its normal
//   disk emitter      the same (a uniform point of the disk)
//                     (either side with probability 1/2 when two-sided)
//   sphere emitter    uniform point on the sphere, cosine-weighted about the normal
//   point light       uniform direction
//   spot light        uniform direction in its cutoff cone (pdf 1 / (2 pi (1 - cos cutoff))),
//                     power times the falloff of that direction
//   directional       its direction (or one in its cone of angular radius), origin on the
//                     disk of the scene's bounding sphere perpendicular to it, upstream
//   environment       uniform direction d, origin on the disk of the scene's bounding
//                     sphere (radius R) perpendicular to d, upstream of the scene
// and the photon carries power Phi = Le cos / (pmf * p_A * p_omega): for an area
// light Le * A * pi (x2 two-sided) / pmf, for a point light 4 pi I / pmf, for a spot
// I falloff 2 pi (1 - cos cutoff) / pmf, for a directional light E pi R^2 / pmf, for the
// environment 4 pi * pi R^2 * L / pmf. The caller divides by the photon count.
// Under an open shutter (built with -DSCENE_MOTION) the photons of a pass leave the lights in
// their state at the pass's time: a moving emitter where it is then (its area then), a keyed
// point or spot light's position, axis, cone and intensity then, a keyed directional light's
// direction, angular radius and irradiance then.
#ifndef LIGHTS_LIGHT_EMIT_CL
#define LIGHTS_LIGHT_EMIT_CL

#include "lights/light.cl"

typedef struct {
    float3 o;
    float3 d;
    float3 power;
} EmittedPhoton;

// Scalar (LANES == 1) only: the photon pass traces one photon per work-item.
// scene_center, scene_radius: the bounding sphere (for environment photons).
// time: the pass's time over the shutter (0..1), read only with -DSCENE_MOTION.
inline int light_emit(const SceneData* sd, float u_sel, float2 u_pos, float2 u_dir, float time,
                      float3 scene_center, float scene_radius, EmittedPhoton* ph) {
    if (sd->n_lights == 0) return 0;
    int light = light_select(sd, u_sel);
    float4 h = sd->lights[LIGHT_REC_FLOAT4S * light];                      // type index flags pmf
    float4 c = sd->lights[LIGHT_REC_FLOAT4S * light + LIGHT_REC_LE / 4];  // le area
    int type = (int)h.x;
    int flags = (int)h.z;
    float pmf = h.w;
    if (pmf <= 0.0f) return 0;
    float4 pc = sd->lights[LIGHT_REC_FLOAT4S * light + LIGHT_REC_POSITION / 4];   // position, cos_outer
    float4 dc = sd->lights[LIGHT_REC_FLOAT4S * light + LIGHT_REC_DIRECTION / 4];  // axis, cos_inner
#ifdef SCENE_MOTION
    // a keyed point, spot or directional light: its state then (a directional light's travel direction, angular
    // radius and irradiance ride in the same rows as a spot's axis, cutoff and intensity: worker/light_keys.py)
    if ((flags & PRIM_FLAG_MOVING) && (type == LIGHT_POINT || type == LIGHT_SPOT || type == LIGHT_DIRECTIONAL)) {
        const MovingPointLight ml = light_moving_point_light(sd, light, time, 1);
        pc = (float4)(ml.p, ml.cos_outer);
        dc = (float4)(ml.axis, ml.cos_inner);
        c.xyz = ml.Le;
    }
#endif
    if (type == LIGHT_POINT) {
        ph->o = pc.xyz;
        ph->d = square_to_uniform_sphere(u_dir);
        ph->power = c.xyz * (4.0f * PI_F / pmf);
        return 1;
    }
    if (type == LIGHT_SPOT || type == LIGHT_DIRECTIONAL) {
        float3 t, b;
        onb_from_normal(dc.xyz, &t, &b);
        float3 w = square_to_uniform_cone(u_dir, pc.w);
        float3 d = pc.w < 1.0f ? to_world(w, t, b, dc.xyz) : dc.xyz;
        ph->d = d;
        if (type == LIGHT_SPOT) {
            ph->o = pc.xyz;
            ph->power = c.xyz * (spot_falloff(w.z, pc.w, dc.w) * TWO_PI_F * (1.0f - pc.w) / pmf);
        } else {
            float3 dt, db;
            onb_from_normal(d, &dt, &db);
            float2 disk = square_to_disk(u_pos) * scene_radius;
            ph->o = scene_center - d * (scene_radius * 1.001f) + disk.x * dt + disk.y * db;
            ph->power = c.xyz * (PI_F * scene_radius * scene_radius / pmf);
        }
        return 1;
    }
    if (type == LIGHT_ENVIRONMENT) {
        float3 d = -square_to_uniform_sphere(u_dir);   // travel direction
        float3 t, b;
        onb_from_normal(d, &t, &b);
        float2 disk = square_to_disk(u_pos) * scene_radius;
        ph->o = scene_center - d * (scene_radius * 1.001f) + disk.x * t + disk.y * b;
        ph->d = d;
        ph->power = c.xyz * (4.0f * PI_F * PI_F * scene_radius * scene_radius / pmf);
        return 1;
    }
    float3 p, n;
    float area = c.w;
#ifdef SCENE_MOTION
    if ((flags & PRIM_FLAG_MOVING) && (type == LIGHT_TRIANGLE || type == LIGHT_DISK)) {  // where it is then
        light_moving_point(sd, light, type == LIGHT_DISK, time, 1, u_pos, &p, &n, &area);
    } else
#endif
    if (type == LIGHT_TRIANGLE) {
        light_triangle_point(sd, light, (int)h.y, u_pos, &p, &n);
    } else if (type == LIGHT_DISK) {
        light_disk_point(sd, light, (int)h.y, u_pos, &p, &n);
    } else {
        float4 sph = sd->spheres[(int)h.y];
#ifdef SCENE_MOTION
        if (flags & PRIM_FLAG_MOVING) {  // where it is then, its area then
            sph = light_moving_sphere(sd, light, time, 1);
            area = 4.0f * PI_F * sph.w * sph.w;
        }
#endif
        n = square_to_uniform_sphere(u_pos);
        p = sph.xyz + sph.w * n;
        if (flags & PRIM_FLAG_FLIPPED) n = -n;
    }
    float sides = 1.0f;
    if (flags & PRIM_FLAG_EMIT_TWO_SIDED) {
        sides = 2.0f;
        // Reuse the direction sample's first coordinate to pick the side, keeping it uniform.
        if (u_dir.x < 0.5f) { n = -n; u_dir.x = 2.0f * u_dir.x; } else { u_dir.x = 2.0f * u_dir.x - 1.0f; }
    }
    float3 t, b;
    onb_from_normal(n, &t, &b);
    ph->d = to_world(square_to_cosine_hemisphere(u_dir), t, b, n);
    ph->o = offset_origin(p, n, ph->d);
    ph->power = c.xyz * (area * PI_F * sides / pmf);
    return 1;
}

#endif
