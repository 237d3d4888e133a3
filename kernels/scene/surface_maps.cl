// Surface maps: textured roughness / metallic / base colour, tangent-space normal
// maps and the uv tangent frame of anisotropic roughness (service/scene/materials.py
// and docs/surface-maps.md are the manual; worker/surface_maps.py writes the records).
// Included by scene/scene_data.cl only in programs built with -DSCENE_MAPS (a scene
// with a material that has maps), so that every other scene runs the code it ran before.
//
// A material with maps has MAT_FLAG_MAPS and the index of its MATERIAL_MAPS record in
// its flags (kernels/layout/materials.py). The tangent frame at a hit: triangles
// interpolate their vertex tangents (tri_normals rows named by TRI_UV.tangents: a mesh's
// own, or computed at load in the MikkTSpace convention, worker/tangents.py), spheres
// take dp/du of their (u, v) (textures/texture_lookup.cl: sphere_uv), (n.z, 0, -n.x) for
// the outward normal n; then Gram-Schmidt against the shading normal. The bitangent is
// sign x (n x t), along +v.
// An emitter's texture (a shape's emission_texture) multiplies its radiance where a ray
// hits it (surface_emission) and where next-event estimation samples it (light_sample:
// light_emission_scale); the emissions buffer's fourth word holds its index + 1.
// Lane-generic (core/lanes.cl).
#ifndef SCENE_SURFACE_MAPS_CL
#define SCENE_SURFACE_MAPS_CL

// The factor of emission `em` (per lane; < 0: none) at (u, v): its texture there, else 1.
inline lv3 emission_texture_scale(const SceneData* sd, li em, lv2 uv) {
    const li tex = em >= 0 ? lf_to_li(gather_f4(sd->emissions, em >= 0 ? em : LI(0)).w) - 1 : LI(-1);
    const li has = tex >= 0;
    lv3 k = v3_splat(LF(1.0f));
    if (lany(has)) k = v3_sel(has, texture_eval(sd->texels, sd->tex_info, sd->tex_levels, has ? tex : LI(0), uv, LF(0.0f)), k);
    return k;
}

// The emission factor at point p of the emitting triangle or sphere `index` of a light of
// type `type` (LIGHT_TRIANGLE / LIGHT_SPHERE; other lanes: 1): its (u, v) from p.
inline lv3 light_emission_scale(const SceneData* sd, li type, li index, lv3 p) {
    const li tri = (type == LIGHT_TRIANGLE) | (type == LIGHT_DISK), sph = type == LIGHT_SPHERE;  // a disk: its triangle A's
    li em = LI(-1);
    if (lany(tri)) em = tri ? gather_i4(sd->tri_info, tri ? index : LI(0)).z : em;
    if (lany(sph)) em = sph ? gather_i4(sd->sphere_info, sph ? index : LI(0)).z : em;
    const li tex = em >= 0 ? lf_to_li(gather_f4(sd->emissions, em >= 0 ? em : LI(0)).w) - 1 : LI(-1);
    if (!lany(tex >= 0)) return v3_splat(LF(1.0f));
    lv2 uv = v2(LF(0.0f), LF(0.0f));
    const li ttri = tri & (tex >= 0);
    if (lany(ttri)) {  // p's barycentrics in the triangle, then its vertices' (u, v)
        const li i = ttri ? index : LI(0);
        const lv3 p0 = gather_f3(sd->tri_verts, 3 * i);
        const lv3 e1 = v3_sub(gather_f3(sd->tri_verts, 3 * i + 1), p0), e2 = v3_sub(gather_f3(sd->tri_verts, 3 * i + 2), p0);
        const lv3 q = v3_sub(p, p0);
        const lf d00 = v3_dot(e1, e1), d01 = v3_dot(e1, e2), d11 = v3_dot(e2, e2), d20 = v3_dot(q, e1), d21 = v3_dot(q, e2);
        const lf den = d00 * d11 - d01 * d01;
        const lf inv = den > 0.0f ? 1.0f / den : LF(0.0f);
        const lf b1 = (d11 * d20 - d01 * d21) * inv, b2 = (d00 * d21 - d01 * d20) * inv, b0 = 1.0f - b1 - b2;
        const li w = TRI_UV_WORDS * i;
        const lf tu = b0 * gather_f(sd->tri_uvs, w) + b1 * gather_f(sd->tri_uvs, w + 2) + b2 * gather_f(sd->tri_uvs, w + 4);
        const lf tv = b0 * gather_f(sd->tri_uvs, w + 1) + b1 * gather_f(sd->tri_uvs, w + 3) + b2 * gather_f(sd->tri_uvs, w + 5);
        uv = v2(ttri ? tu : uv.x, ttri ? tv : uv.y);
        const li tdisk = ttri & (type == LIGHT_DISK);
        if (lany(tdisk)) {  // the triangle's (u, v) are the disk's local (x, y) (affine beyond the triangle too)
            const lv2 duv = disk_uv(uv);
            uv = v2(tdisk ? duv.x : uv.x, tdisk ? duv.y : uv.y);
        }
    }
    const li tsph = sph & (tex >= 0);
    if (lany(tsph)) {
        const lv4 c = gather_f4(sd->spheres, tsph ? index : LI(0));
        const lv2 suv = sphere_uv(v3_scale(v3_sub(p, v4_xyz(c)), 1.0f / c.w));  // the outward normal
        uv = v2(tsph ? suv.x : uv.x, tsph ? suv.y : uv.y);
    }
    return emission_texture_scale(sd, (tex >= 0) ? em : LI(-1), uv);
}

// The unit tangent along +u at the hit (prim, barycentrics u v) orthogonal to the unit n, the
// bitangent's sign in *sign; *ok: the lanes that have one (a degenerate one falls back).
inline lv3 surface_uv_tangent(const SceneData* sd, const Surface* s, li prim, lf u, lf v, lv3 n, lf* sign, li* ok) {
    const li sph = prim < 0;
    lv3 t = v3_splat(LF(0.0f));
    lf w = LF(1.0f);
    const li tri = !sph;
    if (lany(tri)) {
        const li row = lf_as_li(gather_f(sd->tri_uvs, (tri ? prim : LI(0)) * TRI_UV_WORDS + TRI_UV_TANGENTS));
        const li has = tri & (row >= 0);
        if (lany(has)) {
            const li r = has ? row : LI(0);
            const lv4 t0 = gather_f4(sd->tri_normals, r), t1 = gather_f4(sd->tri_normals, r + 1), t2 = gather_f4(sd->tri_normals, r + 2);
            const lf b0 = 1.0f - u - v;
            lv3 tt = v3_add(v3_add(v3_scale(v4_xyz(t0), b0), v3_scale(v4_xyz(t1), u)), v3_scale(v4_xyz(t2), v));
#ifdef SCENE_MOTION
            // a moving triangle's tangents are the frame's: turned to the ray's time (scene_data.cl)
            const li moving = has & ((s->flags & PRIM_FLAG_MOVING) != 0);
            if (lany(moving)) tt = motion_turn_tangent(sd, prim, s->time, moving, tt);
#endif
            t = v3_sel(has, tt, t);
            const lf ws = b0 * t0.w + u * t1.w + v * t2.w;
            w = has ? (ws < 0.0f ? LF(-1.0f) : LF(1.0f)) : w;
        }
    }
    if (lany(sph)) {
        const li flipped = (s->flags & PRIM_FLAG_FLIPPED) != 0;
        const lv3 no = v3_sel(flipped, v3_neg(s->ng), s->ng);  // the outward normal
        t = v3_sel(sph, v3(no.z, LF(0.0f), -no.x), t);
        w = sph ? (flipped ? LF(-1.0f) : LF(1.0f)) : w;  // inward normals: keep the bitangent along +v
    }
    t = v3_sub(t, v3_scale(n, v3_dot(n, t)));
    const lf len = v3_length(t);
    *ok = len > 1e-6f;
    *sign = w;
    return v3_scale(t, *ok ? 1.0f / len : LF(0.0f));
}

// Apply the maps of material *m at surface *s (the hit: prim, barycentrics u v; seen along
// d by a ray cone cone_width wide there): its parameters from the roughness / base-colour
// textures, s->ns from the normal map. Returns the lanes whose shading frame follows the
// uv tangent (material_uv_frame).
inline li material_apply_maps(const SceneData* sd, Material* m, Surface* s, li prim, lf u, lf v, lf cone_width, lv3 d) {
    const li has = (m->flags & MAT_FLAG_MAPS) != 0;
    if (!lany(has)) return LI(0);
    const li rec = has ? (m->flags >> MAT_MAPS_SHIFT) * MAT_REC_FLOAT4S : LI(0);
    const lv4 a = gather_f4(sd->materials, rec);  // roughness, base_color, normal, normal_scale
    const lf uv_frame = gather_f((__global const float*)sd->materials, 4 * rec + MAT_MAPS_UV_FRAME);
    const lf width = cone_footprint(cone_width, d, s->ng) * s->uvd;
    const li rt = has ? lf_to_li(a.x) - 1 : LI(-1);
    li on = rt >= 0;
    if (lany(on)) {
        const lv3 c = texture_eval(sd->texels, sd->tex_info, sd->tex_levels, on ? rt : LI(0), s->uv, width);
        const li gltf = on & (m->type == MAT_GLTF_PBR);
        const li rc = on & (m->type == MAT_ROUGH_CONDUCTOR);
        const li c2a = on & ((m->type == MAT_ROUGH_DIELECTRIC) | (m->type == MAT_ROUGH_PLASTIC));
        const lf r = lf_min(lf_max(c.x, LF(0.01f)), LF(1.0f));
        const lf alpha = r * r;  // the rough types' GGX alpha, isotropic
        // gltf_pbr: glTF's metallicRoughness channels, B x metallic, G x roughness (>= 0.01 as the contract's)
        m->p0 = gltf ? m->p0 * c.z : (rc ? alpha : m->p0);
        m->p1 = gltf ? lf_max(m->p1 * c.y, LF(0.01f)) : (rc ? alpha : m->p1);
        m->c2 = v3(c2a ? alpha : m->c2.x, c2a ? alpha : m->c2.y, m->c2.z);
    }
    const li bt = has ? lf_to_li(a.y) - 1 : LI(-1);
    on = bt >= 0;
    if (lany(on)) {
        const lv3 c = texture_eval(sd->texels, sd->tex_info, sd->tex_levels, on ? bt : LI(0), s->uv, width);
        m->c0 = v3_sel(on, v3_mul(m->c0, c), m->c0);
    }
    const li nt = has ? lf_to_li(a.z) - 1 : LI(-1);
    on = nt >= 0;
    if (lany(on)) {
        const lv3 c = texture_eval(sd->texels, sd->tex_info, sd->tex_levels, on ? nt : LI(0), s->uv, width);
        lf sign;
        li ok;
        const lv3 t = surface_uv_tangent(sd, s, prim, u, v, s->ns, &sign, &ok);
        const lv3 b = v3_scale(v3_cross(s->ns, t), sign);
        const lf tx = (2.0f * c.x - 1.0f) * a.w, ty = (2.0f * c.y - 1.0f) * a.w, tz = 2.0f * c.z - 1.0f;
        const lv3 n = v3_add(v3_add(v3_scale(t, tx), v3_scale(b, ty)), v3_scale(s->ns, tz));
        const lf len = v3_length(n);
        // a flat texel (x = y = 0) leaves the interpolated normal as it is, bit for bit
        const li tilt = on & ok & (len > 1e-6f) & ((tx != 0.0f) | (ty != 0.0f));
        s->ns = v3_sel(tilt, v3_scale(n, 1.0f / len), s->ns);
    }
    return has & (uv_frame > 0.0f);
}

// The shading frame (*t, *b) around the oriented shading normal ns along the uv tangent, in
// the lanes `on` that have one (the others keep theirs).
inline void material_uv_frame(const SceneData* sd, const Surface* s, li prim, lf u, lf v, lv3 ns, li on, lv3* t, lv3* b) {
    lf sign;
    li ok;
    const lv3 tu = surface_uv_tangent(sd, s, prim, u, v, ns, &sign, &ok);
    const li use = on & ok;
    *t = v3_sel(use, tu, *t);
    *b = v3_sel(use, v3_cross(ns, tu), *b);
}

// A mapped shading normal that would mirror wo below the geometric surface is bent toward
// the geometric normal until the mirror direction leaves just above it (Blender Cycles'
// ensure_valid_reflection, its threshold min(0.9 wo.ng, 0.01)): the usual fix against
// normal maps that face away from the viewer. ng: oriented to wo's side; lanes `on` only.
inline lv3 shading_normal_fix(lv3 ns, lv3 ng, lv3 wo, li on) {
    const lv3 r = v3_sub(v3_scale(ns, 2.0f * v3_dot(wo, ns)), wo);
    const lf rz = v3_dot(r, ng);
    const lf thresh = lf_min(0.9f * v3_dot(wo, ng), LF(0.01f));
    const li bad = on & (rz < thresh);
    if (!lany(bad)) return ns;
    lv3 rt = v3_sub(r, v3_scale(ng, rz));
    const lf lt = v3_length(rt);
    rt = v3_scale(rt, lt > 1e-7f ? lf_sqrt(lf_max(1.0f - thresh * thresh, LF(0.0f))) / lt : LF(0.0f));
    const lv3 h = v3_add(wo, v3_add(rt, v3_scale(ng, thresh)));
    const lf lh = v3_length(h);
    return v3_sel(bad & (lh > 1e-7f), v3_scale(h, 1.0f / lh), ns);
}

#endif
