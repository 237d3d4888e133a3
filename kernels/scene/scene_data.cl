// Everything an integrator reads about the scene besides the intersection core:
// per-primitive shading data, materials, emitters and the light list. Written
// by worker/scene_compile.py; the records, flags and lane-table rows are declared
// in kernels/layout/ (scene_records.py, materials.py, lights.py, lanes.py).
//
//   tri_verts   float4 x3 per triangle: world-space p0 p1 p2
//   tri_normals float4 x3 per triangle: shading normals (w = 1) or none (w = 0); in scenes
//               with surface maps, then the vertex tangents (xyz, w the bitangent's sign)
//               of the triangles that need them (scene/surface_maps.cl)
//   tri_info    int4 per triangle: (material, light or -1, emission or -1, flags)
//   spheres     float4 per sphere: (center, radius)
//   sphere_info int4 per sphere: (material, light or -1, emission or -1, flags)
//   emissions   float4 per emitting shape: radiance rgb, its texture index + 1 (0: none;
//               read only with -DSCENE_MAPS)
//   lights      LIGHT_REC_FLOAT4S float4 per light (kernels/layout/lights.py: LIGHT), then the light motion
//               table of the lights that move over an open shutter (worker/light_motion.py)
//   light_table float2 per light: the alias table of the selection pmf (Walker/Vose):
//               (probability of keeping column i, alias index as int bits)
//   tri_ng      float4 per triangle: unit geometric normal, w = 1 where shading normals exist
//   tri_uvs     float x8 per triangle: texture coordinates (u, v) of p0 p1 p2, then the
//               (u, v) units per world unit, sqrt(uv area / area), and the tangents' first
//               row in tri_normals (int bits, -1: none) (read only on primitives flagged textured),
//               and the vertex colours' first row in tri_normals (int bits; read only on
//               triangles flagged vertex-coloured)
//   materials   the material records, then the maps records of the materials with maps
//   texels, tex_info, tex_levels: the textures (textures/texture_lookup.cl)
//   envmap      the environment image: header, radiance, sampling arrays (lights/envmap.cl)
//   tables      lane tables (worker/scene_compile.py: lane_tables): the same light,
//               alias and material data by field, LANE_TABLE_W columns per row, for
//               scenes with at most LANE_TABLE_W lights (materials): a packet reads a
//               field for all its lanes with one register permute, not a gather
// flags: bit 0 emission two-sided, bit 1 normals flipped (spheres), bit 2 textured
// material (the hit computes its (u, v)), bit 4 vertex colours (a mesh's `colors`: the hit
// interpolates them; they multiply the base colour, material_apply_texture), bit 5 a disk (its
// triangle's (u, v) are the local (x, y), turned into the disk's polar (u, v): textures/texture_lookup.cl disk_uv)
// (bit 6 a moving triangle, bit 7 a material with a back face's material after it: PRIM_FLAG_BACK_MATERIAL)
//
// Lane-generic (core/lanes.cl): a Surface holds one hit or a packet's.
#ifndef SCENE_SCENE_DATA_CL
#define SCENE_SCENE_DATA_CL

#include "geometry/scene_intersect.cl"
#include "core/lanes.cl"
#include "bsdfs/bsdf.cl"
#include "textures/texture_lookup.cl"

// PRIM_FLAG_*, the LT_* rows, LANE_TABLE_W and SCENE_DATA_PARAMS: kernels/layout/.

typedef struct {
    __global const float4* tri_verts;
    __global const float4* tri_normals;
    __global const int4* tri_info;
    __global const float4* spheres;
    __global const int4* sphere_info;
    __global const float4* materials;
    __global const float4* emissions;
    __global const float4* lights;
    __global const float2* light_table;
    __global const float4* tri_ng;
    __global const float* tables;
    __global const float* tri_uvs;
    __global const float4* texels;
    __global const float4* tex_info;
    __global const float4* tex_levels;
    __global const float* envmap;   // the environment image (lights/envmap.cl: envmap_of), if any
    int n_lights;
    int env_light;
    int n_materials;
} SceneData;

#define LT_ROW(sd, r) ((sd)->tables + (r) * LANE_TABLE_W)
#ifdef SCENE_NO_LANE_TABLES   // tests: the gather paths on any scene
#define LIGHT_TABLES(sd) 0
#define MATERIAL_TABLES(sd) 0
#else
#define LIGHT_TABLES(sd) ((sd)->n_lights <= LANE_TABLE_W)
#define MATERIAL_TABLES(sd) ((sd)->n_materials <= LANE_TABLE_W)
#endif

// The scene data of a kernel's SCENE_DATA_PARAMS:
//   SceneData sd = scene_data(SCENE_DATA_PARAMS_ARGS);
inline SceneData scene_data(SCENE_DATA_PARAMS) {
    SceneData sd;
    sd.tri_verts = sd_tri_verts;
    sd.tri_normals = sd_tri_normals;
    sd.tri_info = sd_tri_info;
    sd.spheres = sd_spheres;
    sd.sphere_info = sd_sphere_info;
    sd.materials = sd_materials;
    sd.emissions = sd_emissions;
    sd.lights = sd_lights;
    sd.light_table = sd_light_table;
    sd.tri_ng = sd_tri_ng;
    sd.tables = sd_tables;
    sd.tri_uvs = sd_tri_uvs;
    sd.texels = sd_texels;
    sd.tex_info = sd_tex_info;
    sd.tex_levels = sd_tex_levels;
    sd.envmap = sd_envmap;
    sd.n_lights = sd_n_lights;
    sd.env_light = sd_env_light;
    sd.n_materials = sd_n_materials;
    return sd;
}

// A surface point seen by a ray.
typedef struct {
    lv3 p;      // position
    lv3 ng;     // geometric normal (the emitting / front side)
    lv3 ns;     // shading normal, same hemisphere as ng
    li material;
    li light;     // index in the light list, or -1
    li emission;  // index in emissions, or -1
    li flags;
    lv2 uv;       // texture coordinates: set where flags has PRIM_FLAG_TEXTURED, else 0
    lf uvd;       // (u, v) units per world unit around p (the same lanes)
    lv3 color;    // the interpolated vertex colour where flags has PRIM_FLAG_VERTEX_COLOR, else 1
#ifdef SCENE_MOTION
    lf time;      // the ray's time over the shutter (surface_at_time; 0 until it is called)
#endif
} Surface;

// The surface of a hit at distance t along o + t d: prim >= 0 a triangle (u, v
// its barycentrics), prim < 0 the sphere -(prim + 1). prim must be a valid
// primitive in every lane.
inline Surface surface_at_hit(const SceneData* sd, lv3 o, lv3 d, lf t, lf u, lf v, li prim) {
    Surface s;
    li sph = prim < 0;
    li4 info;
    info.x = info.y = info.z = info.w = LI(0);
    s.p = s.ng = s.ns = v3_splat(LF(0.0f));
    if (!lall(sph)) {
        li i = sph ? LI(0) : prim;
        // o + t d: its rounding (~1e-7 t) is far below the origin offset of the next ray
        s.p = v3_madd(o, d, t);
        const lv4 g = gather_f4(sd->tri_ng, i);
        s.ng = v4_xyz(g);
        s.ns = s.ng;
        li smooth = g.w > 0.0f;
        if (lany(smooth)) {
            li i3 = 3 * i;
            lf b0 = 1.0f - u - v;
            lv3 n0 = gather_f3(sd->tri_normals, i3);
            lv3 n1 = gather_f3(sd->tri_normals, i3 + 1);
            lv3 n2 = gather_f3(sd->tri_normals, i3 + 2);
            lv3 n = v3_add(v3_add(v3_scale(n0, b0), v3_scale(n1, u)), v3_scale(n2, v));
            lf len = v3_length(n);
            lv3 ns = v3_sel(len > 1e-12f, v3_scale(n, 1.0f / len), s.ng);
            ns = v3_sel(v3_dot(ns, s.ng) < 0.0f, v3_neg(ns), ns);
            s.ns = v3_sel(smooth, ns, s.ng);
        }
        info = gather_i4(sd->tri_info, i);
    }
    if (lany(sph)) {
        li i = sph ? -prim - 1 : LI(0);
        lv4 c = gather_f4(sd->spheres, i);
        li4 si = gather_i4(sd->sphere_info, i);
        lv3 centre = v4_xyz(c);
        lv3 n = v3_normalize(v3_sub(v3_madd(o, d, t), centre));
        lv3 p = v3_madd(centre, n, c.w);  // re-project: removes the error of o + t d
        const li ell = sph & ((si.w & PRIM_FLAG_ELLIPSOID) != 0);
        if (lany(ell)) {  // the intersector's world normal (octahedral in u, v: geometry/ellipsoid_intersector.cl)
            const lf ez = 1.0f - lf_abs(u) - lf_abs(v);
            const lf ex = ez >= 0.0f ? u : (1.0f - lf_abs(v)) * (u >= 0.0f ? LF(1.0f) : LF(-1.0f));
            const lf ey = ez >= 0.0f ? v : (1.0f - lf_abs(u)) * (v >= 0.0f ? LF(1.0f) : LF(-1.0f));
            n = v3_sel(ell, v3_normalize(v3(ex, ey, ez)), n);
            p = v3_sel(ell, v3_madd(o, d, t), p);
        }
        n = v3_sel((si.w & PRIM_FLAG_FLIPPED) != 0, v3_neg(n), n);
        s.p = v3_sel(sph, p, s.p);
        s.ng = v3_sel(sph, n, s.ng);
        s.ns = v3_sel(sph, n, s.ns);
        info.x = sph ? si.x : info.x;
        info.y = sph ? si.y : info.y;
        info.z = sph ? si.z : info.z;
        info.w = sph ? si.w : info.w;
    }
    // a two_sided with a back face's material (PRIM_FLAG_BACK_MATERIAL): its record follows the front one's
    // (worker/scene_compile.py add_record), flagged two-sided, so a ray that meets the back face shades it as a front
    const li has_back = (info.w & PRIM_FLAG_BACK_MATERIAL) != 0;
    s.material = info.x;
    if (lany(has_back)) s.material = (has_back & (v3_dot(d, s.ng) > 0.0f)) ? info.x + 1 : info.x;
    s.light = info.y;
    s.emission = info.z;
    s.flags = info.w;
    s.uv = v2(LF(0.0f), LF(0.0f));
    s.uvd = LF(0.0f);
    const li textured = (info.w & PRIM_FLAG_TEXTURED) != 0;
    if (lany(textured)) {
        // triangles: the barycentric blend of the vertices' (u, v); spheres: from the normal,
        // with u running 2 pi r and v pi r of the sphere
        const li i8 = sph ? LI(0) : TRI_UV_WORDS * prim;  // TRI_UV_UV: (u, v) of p0, p1, p2
        const lf b0 = 1.0f - u - v;
        const lf tu = b0 * gather_f(sd->tri_uvs, i8) + u * gather_f(sd->tri_uvs, i8 + 2) + v * gather_f(sd->tri_uvs, i8 + 4);
        const lf tv = b0 * gather_f(sd->tri_uvs, i8 + 1) + u * gather_f(sd->tri_uvs, i8 + 3) + v * gather_f(sd->tri_uvs, i8 + 5);
        const lf tri_uvd = gather_f(sd->tri_uvs, i8 + TRI_UV_UV_PER_WORLD);
        const lv2 suv = sphere_uv(v3_sel((info.w & PRIM_FLAG_FLIPPED) != 0, v3_neg(s.ng), s.ng));
        lf sph_uvd = LF(0.0f);
        if (lany(sph)) sph_uvd = sph ? 0.22507908f / gather_f4(sd->spheres, sph ? -prim - 1 : LI(0)).w : sph_uvd;  // 1/(pi sqrt2 r)
        s.uv = v2(textured ? (sph ? suv.x : tu) : LF(0.0f), textured ? (sph ? suv.y : tv) : LF(0.0f));
        s.uvd = textured ? (sph ? sph_uvd : tri_uvd) : LF(0.0f);
        const li disk = textured & ((info.w & PRIM_FLAG_DISK) != 0);
        if (lany(disk)) {  // a disk's triangle interpolates its local (x, y): its (u, v) are polar, over pi times the area
            const lv2 duv = disk_uv(s.uv);
            s.uv = v2(disk ? duv.x : s.uv.x, disk ? duv.y : s.uv.y);
            s.uvd = disk ? s.uvd * 0.56418958f : s.uvd;  // 1/sqrt(pi): sqrt((u, v) area 1 / world area pi r^2)
        }
    }
    s.color = v3_splat(LF(1.0f));
#ifdef SCENE_MOTION
    s.time = LF(0.0f);
#endif
    const li colored = (info.w & PRIM_FLAG_VERTEX_COLOR) != 0;  // triangles only
    if (lany(colored)) {
        // the barycentric blend of the vertices' colours (tri_normals rows named by TRI_UV.colors)
        const li row = lf_as_li(gather_f(sd->tri_uvs, (colored ? prim : LI(0)) * TRI_UV_WORDS + TRI_UV_COLORS));
        const li r = colored ? row : LI(0);
        const lf b0 = 1.0f - u - v;
        const lv3 c = v3_add(v3_add(v3_scale(gather_f3(sd->tri_normals, r), b0), v3_scale(gather_f3(sd->tri_normals, r + 1), u)),
                             v3_scale(gather_f3(sd->tri_normals, r + 2), v));
        s.color = v3_sel(colored, c, s.color);
    }
    return s;
}

#ifdef SCENE_MOTION
// A moving triangle's normals at the ray's time (PRIM_FLAG_MOVING; built with -DSCENE_MOTION, so that a scene
// where nothing moves keeps its program). surface_at_hit gives the frame's normals; the shape's motion rows
// (TRI_UV.motion: K steps of the columns a, b, c of the linear map L carrying the frame's geometry to that step;
// worker/motion_blur.py motion_table) are interpolated at the time as the vertices are (segment j of K - 1, the
// steps evenly spaced over the shutter), and cof(L) = [b x c, c x a, a x b] turns the geometric normal into the
// normal of the triangle the ray hit, and the shading normal likewise (renormalised, in ng's hemisphere).
// The hit point is o + t d already; (u, v), colours and texture coordinates are per vertex: unchanged. The
// vertex tangents of normal maps turn with L (motion_turn_tangent, where surface_uv_tangent reads them: the
// Surface keeps the time).
inline lv3 motion_turn(lv3 a, lv3 b, lv3 c, lv3 n) {
    return v3_add(v3_add(v3_scale(v3_cross(b, c), n.x), v3_scale(v3_cross(c, a), n.y)), v3_scale(v3_cross(a, b), n.z));
}

// The columns a, b, c of a moving triangle's linear map L at `time` (lanes `moving`; the others get the
// first row's, unused): its motion rows interpolated as its vertices are.
inline void motion_map_at(const SceneData* sd, li prim, lf time, li moving, lv3* a, lv3* b, lv3* c) {
    const li r = moving ? lf_as_li(gather_f(sd->tri_uvs, (moving ? prim : LI(0)) * TRI_UV_WORDS + TRI_UV_MOTION)) : LI(0);
    const li segs = lf_to_li(gather_f4(sd->tri_normals, r).w);  // K - 1
    const lf x = time * li_to_lf(segs);
    li j = lf_to_li(x);  // x >= 0: the integer part
    j = j > segs - 1 ? segs - 1 : j;
    j = j < 0 ? LI(0) : j;
    const lf f = x - li_to_lf(j);
    const li r0 = r + 3 * j, r1 = r0 + 3;
    *a = v3_add(gather_f3(sd->tri_normals, r0), v3_scale(v3_sub(gather_f3(sd->tri_normals, r1), gather_f3(sd->tri_normals, r0)), f));
    *b = v3_add(gather_f3(sd->tri_normals, r0 + 1),
                v3_scale(v3_sub(gather_f3(sd->tri_normals, r1 + 1), gather_f3(sd->tri_normals, r0 + 1)), f));
    *c = v3_add(gather_f3(sd->tri_normals, r0 + 2),
                v3_scale(v3_sub(gather_f3(sd->tri_normals, r1 + 2), gather_f3(sd->tri_normals, r0 + 2)), f));
}

// A vector of the frame's surface (a tangent: it turns with L itself, where a normal turns with cof(L)) at
// `time`, in the lanes `moving` (scene/surface_maps.cl: surface_uv_tangent turns the vertex tangents so).
inline lv3 motion_turn_tangent(const SceneData* sd, li prim, lf time, li moving, lv3 t) {
    lv3 a, b, c;
    motion_map_at(sd, prim, time, moving, &a, &b, &c);
    return v3_sel(moving, v3_add(v3_add(v3_scale(a, t.x), v3_scale(b, t.y)), v3_scale(c, t.z)), t);
}

inline void surface_at_time(const SceneData* sd, Surface* s, li prim, lf time) {
    s->time = time;
    const li moving = (prim >= 0) & ((s->flags & PRIM_FLAG_MOVING) != 0);
    if (!lany(moving)) return;
    lv3 a, b, c;
    motion_map_at(sd, prim, time, moving, &a, &b, &c);
    const lv3 ng = v3_normalize(motion_turn(a, b, c, s->ng));
    lv3 ns = v3_normalize(motion_turn(a, b, c, s->ns));
    ns = v3_sel(v3_dot(ns, ng) < 0.0f, v3_neg(ns), ns);
    s->ng = v3_sel(moving, ng, s->ng);
    s->ns = v3_sel(moving, ns, s->ns);
}
#endif

// The world width on a surface of a ray cone `width` wide where it meets it along d
// (unit) at geometric normal ng: width / |cos|, bounded at grazing angles.
inline lf cone_footprint(lf width, lv3 d, lv3 ng) {
    const lf c = lf_abs(v3_dot(d, ng));
    return width / (c > 0.01f ? c : LF(0.01f));
}

// A plastic's or rough plastic's albedo c0 from a texel rho of its diffuse_reflectance:
// plastic takes rho itself (bsdfs/plastic.cl applies its `nonlinear` mode); rough_plastic's
// c0 is the albedo its device series rho' / (1 - F_dr rho') sums (kernels/layout/materials.py),
// in the linear mode rho / (1 - F_dr + F_dr rho), F_dr = c2.z: worker/scene_compile.py's
// mapping of an RGB albedo, per texel.
inline lv3 plastic_texel_albedo(const Material* m, lv3 rho) {
    const li lin = (m->type == MAT_ROUGH_PLASTIC) & ((m->flags & MAT_FLAG_NONLINEAR) == 0);
    const lf f = lin ? m->c2.z : LF(0.0f);
    return v3(rho.x / (1.0f - f + f * rho.x), rho.y / (1.0f - f + f * rho.y), rho.z / (1.0f - f + f * rho.z));
}

// A material's textured reflectance at surface s, seen along d (unit) by a ray cone
// `cone_width` wide there (0: the finest mip level): p1 holds the texture index + 1
// (0: none; of the microfacet-era types only the plastics' p1 is one, plastic_texel_albedo);
// a Blinn-Phong kd texture is clamped to 1 - ks (c1; 0 for diffuse). Then the
// vertex colour multiplies the base colour c0 of diffuse, blinn_phong and gltf_pbr (glTF:
// baseColorFactor x baseColorTexture x COLOR_0; the texture's factor, surface_maps.cl, also
// multiplies c0, so the order does not matter). Plain packets pay two tests.
inline void material_apply_texture(const SceneData* sd, Material* m, const Surface* s, lf cone_width, lv3 d) {
    const li tex = lf_to_li(m->p1) - 1;
    const li plastic = (m->type == MAT_PLASTIC) | (m->type == MAT_ROUGH_PLASTIC);
    const li has = (tex >= 0) & ((m->type < MAT_ROUGH_CONDUCTOR) | plastic);  // the other microfacet types' p1 is a parameter
    if (lany(has)) {
        const lf footprint = cone_footprint(cone_width, d, s->ng);
        lv3 c = texture_eval(sd->texels, sd->tex_info, sd->tex_levels, has ? tex : LI(0), s->uv, footprint * s->uvd);
        const lv3 clamped = v3(lf_min(c.x, 1.0f - m->c1.x), lf_min(c.y, 1.0f - m->c1.y), lf_min(c.z, 1.0f - m->c1.z));
        // a plastic's texel is clamped to 1, as diffuse's: an albedo
        if (lany(has & plastic)) c = v3_sel(plastic, plastic_texel_albedo(m, v3(lf_min(c.x, 1.0f), lf_min(c.y, 1.0f), lf_min(c.z, 1.0f))), clamped);
        else c = clamped;
        m->c0 = v3_sel(has, c, m->c0);
    }
    const li colored = ((s->flags & PRIM_FLAG_VERTEX_COLOR) != 0) &
                       ((m->type == MAT_DIFFUSE) | (m->type == MAT_BLINN_PHONG) | (m->type == MAT_GLTF_PBR));
    if (lany(colored)) m->c0 = v3_sel(colored, v3_mul(m->c0, s->color), m->c0);
}

// The material of index `index` (per lane): from the lane tables where the scene has few.
inline Material scene_material(const SceneData* sd, li index) {
    return material_load_from(sd->materials, MATERIAL_TABLES(sd) ? LT_ROW(sd, LT_MAT) : 0, index);
}

#ifdef SCENE_MAPS
#include "scene/surface_maps.cl"
#endif

// Radiance leaving an emitting surface toward w (unit, pointing away from it).
inline lv3 surface_emission(const SceneData* sd, const Surface* s, lv3 w) {
    li emits = (s->emission >= 0) & ((v3_dot(s->ng, w) > 0.0f) | ((s->flags & PRIM_FLAG_EMIT_TWO_SIDED) != 0));
    lv3 Le = v3_splat(LF(0.0f));
    if (lany(emits)) Le = v3_sel(emits, gather_f3(sd->emissions, emits ? s->emission : LI(0)), Le);
#ifdef SCENE_MAPS
    if (lany(emits)) Le = v3_mul(Le, emission_texture_scale(sd, emits ? s->emission : LI(-1), s->uv));
#endif
    return Le;
}

// Offset a ray origin off the surface along the geometric normal, to the side of w.
inline lv3 offset_origin(lv3 p, lv3 ng, lv3 w) {
    lf eps = 2.0e-5f * (1.0f + v3_max3(v3_abs(p)));
    return v3_madd(p, ng, v3_dot(w, ng) >= 0.0f ? eps : -eps);
}

#if LANES == 1
inline Surface surface_at(const SceneData* sd, const Ray* ray, const Hit* hit) {
    return surface_at_hit(sd, ray->o, ray->d, hit->t, hit->u, hit->v, hit->prim);
}
#endif

#endif
