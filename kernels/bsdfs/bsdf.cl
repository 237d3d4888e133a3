// The BSDF interface every material implements, in the local shading frame
// (normal = +z). The integrator orients the frame so that wo.z > 0.
//
//   eval(wo, wi)  -> f(wo, wi) * |cos theta_i|       (zero for delta lobes)
//   pdf(wo, wi)   -> solid-angle density of sample() (zero for delta lobes)
//   sample(wo, u) -> wi, weight = f |cos| / pdf, pdf, delta flag; returns the
//                    mask of lanes with a sample
//
// Lane-generic (core/lanes.cl): one text for one sample or a packet, whose lanes
// may have different materials; each material's code runs when any lane has it.
//
// A material record is four float4 written by worker/scene_compile.py:
//   m[0] = (type, flags, p0, p1)   flags bit 0: two-sided, bit 1: F82 (rough conductor),
//                                  bit 4: Beckmann (rough conductor, dielectric, plastic; else GGX)
//   m[1], m[2], m[3] = RGB parameters c0, c1, c2 (see each material's file; the
//   microfacet types' parameters: kernels/layout/materials.py)
//
// plastic (plastic.cl) mixes a delta lobe (its coat's reflection: sampled only, flagged
// delta) with a smooth one (its base: eval and pdf hold this lobe alone).
//
// The microfacet types (rough_conductor, rough_dielectric, rough_plastic,
// gltf_pbr: their own files) use Smith's separable G1(wo) G1(wi), as Mitsuba 3
// and the glTF specification do (microfacet.cl: microfacet_G2_separable; GGX or
// Beckmann by MAT_FLAG_BECKMANN, gltf_pbr GGX only).
#ifndef BSDFS_BSDF_CL
#define BSDFS_BSDF_CL

#include "core/lanes.cl"
#include "sampling/warp.cl"

// MAT_* codes, MAT_FLAG_* and the material record: kernels/layout/materials.py.

typedef struct {
    li type;
    li flags;
    lf p0;     // exponent (blinn_phong, phong), ior (dielectric)
    lf p1;
    lv3 c0;    // reflectance / kd / eta / tint
    lv3 c1;    // ks / k
    lv3 c2;    // tint (conductor)
    li coat;   // rough_plastic: its coat table's float index in `records`, or 0 (kernels/layout/materials.py)
    __global const float* records;  // the materials buffer it came from (rough_plastic's coat tables lie there)
} Material;

// The microfacet-era types (codes from MAT_ROUGH_CONDUCTOR up) read c1 and c2, and their p1
// is a parameter, not a texture index.
inline li material_is_wide(li type) { return type >= MAT_ROUGH_CONDUCTOR; }

// The record of material `index` (per lane). c1 and c2 are loaded only where a
// lane's material uses them (Blinn-Phong, conductor, the microfacet types); elsewhere they are 0.
// table: the materials by field (scene_data.cl's lane tables), or 0: gathers from mats.
inline Material material_load_from(__global const float4* mats, __global const float* table, li index) {
    Material m;
    m.records = (__global const float*)mats;
    if (table) {
        m.type = lf_to_li(lane_table(table + (LT_MAT_TYPE - LT_MAT) * LANE_TABLE_W, index));
        m.flags = lf_to_li(lane_table(table + (LT_MAT_FLAGS - LT_MAT) * LANE_TABLE_W, index));
        m.p0 = lane_table(table + (LT_MAT_P0 - LT_MAT) * LANE_TABLE_W, index);
        m.p1 = lane_table(table + (LT_MAT_P1 - LT_MAT) * LANE_TABLE_W, index);
        m.c0 = lane_table3(table + (LT_MAT_C0 - LT_MAT) * LANE_TABLE_W, index);
        m.c1 = m.c2 = v3_splat(LF(0.0f));
        m.coat = LI(0);
        if (lany((m.type == MAT_BLINN_PHONG) | (m.type == MAT_CONDUCTOR) | material_is_wide(m.type))) {
            m.c1 = lane_table3(table + (LT_MAT_C1 - LT_MAT) * LANE_TABLE_W, index);
            m.c2 = lane_table3(table + (LT_MAT_C2 - LT_MAT) * LANE_TABLE_W, index);
            m.coat = lf_to_li(lane_table(table + (LT_MAT_COAT - LT_MAT) * LANE_TABLE_W, index));
        }
        return m;
    }
    li base = MAT_REC_FLOAT4S * index;
    lv4 h = gather_f4(mats, base);  // type, flags, p0, p1 (words 0-3 of the record)
    m.type = lf_to_li(h.x);
    m.flags = lf_to_li(h.y);
    m.p0 = h.z;
    m.p1 = h.w;
    m.c0 = gather_f3(mats, base + MAT_REC_C0 / 4);
    m.c1 = m.c2 = v3_splat(LF(0.0f));
    m.coat = LI(0);
    if (lany((m.type == MAT_BLINN_PHONG) | (m.type == MAT_CONDUCTOR) | material_is_wide(m.type))) {
        m.c1 = gather_f3(mats, base + MAT_REC_C1 / 4);
        const lv4 c2 = gather_f4(mats, base + MAT_REC_C2 / 4);  // c2 and coat
        m.c2 = v4_xyz(c2);
        m.coat = lf_to_li(c2.w);
    }
    return m;
}

inline Material material_load(__global const float4* mats, li index) { return material_load_from(mats, 0, index); }

typedef struct {
    lv3 wi;
    lv3 weight;   // f * |cos theta_i| / pdf  (for delta lobes: the lobe's throughput)
    lf pdf;       // solid-angle pdf; for delta lobes the discrete probability of the lobe
    li delta;     // a delta (specular) lobe was sampled (a mask)
    lf eta;       // relative index crossed (1 unless refracted): throughput scale for RR
} BsdfSample;

inline li material_is_delta(const Material* m) {
    return (m->type == MAT_MIRROR) | (m->type == MAT_CONDUCTOR) | (m->type == MAT_DIELECTRIC) | (m->type == MAT_THIN_DIELECTRIC);
}

// Orients a material to the side wo is on (front: wo on the geometric normal's side)
// and returns the relative index n_t / n_i across the surface along -wo (1 but for the
// refracting dielectrics): bsdf_sample's eta_rel. A rough dielectric's p0 becomes that
// relative index, because its eval and pdf (next-event estimation) see wo.z > 0 only.
inline lf material_orient(Material* m, li front) {
    li rough = m->type == MAT_ROUGH_DIELECTRIC;
    li refracts = (m->type == MAT_DIELECTRIC) | rough;
    lf eta = refracts ? (front ? m->p0 : 1.0f / m->p0) : LF(1.0f);
    m->p0 = rough ? eta : m->p0;
    return eta;
}

inline lv3 reflect_local(lv3 wo) { return v3(-wo.x, -wo.y, wo.z); }

// s = where(mask, t, s), field by field
inline void bsdf_sample_merge(BsdfSample* s, const BsdfSample* t, li mask) {
    s->wi = v3_sel(mask, t->wi, s->wi);
    s->weight = v3_sel(mask, t->weight, s->weight);
    s->pdf = mask ? t->pdf : s->pdf;
    s->delta = mask ? t->delta : s->delta;
    s->eta = mask ? t->eta : s->eta;
}

#include "bsdfs/fresnel.cl"
#include "bsdfs/diffuse.cl"
#include "bsdfs/blinn_phong.cl"
#include "bsdfs/conductor.cl"
#include "bsdfs/dielectric.cl"
#include "bsdfs/microfacet.cl"
#include "bsdfs/rough_conductor.cl"
#include "bsdfs/rough_dielectric.cl"
#include "bsdfs/thin_dielectric.cl"
#include "bsdfs/rough_plastic.cl"
#include "bsdfs/plastic.cl"
#include "bsdfs/gltf_pbr.cl"
#include "bsdfs/phong.cl"

// The microfacet BSDFs' parameters from a record (kernels/layout/materials.py).

// The rough types' distribution: Beckmann where the flag is set, else GGX (a lane mask).
inline li material_beckmann(const Material* m) { return (m->flags & MAT_FLAG_BECKMANN) != 0; }

inline ConductorFresnel material_conductor_fresnel(const Material* m) {
    ConductorFresnel f;
    f.mode = ((m->flags & MAT_FLAG_F82) != 0) ? LI(CONDUCTOR_FRESNEL_F82) : LI(CONDUCTOR_FRESNEL_IOR);
    f.c0 = m->c0;
    f.c1 = m->c1;
    f.scale = m->c2;
    return f;
}

inline RoughPlastic material_rough_plastic(const Material* m) {
    RoughPlastic p;
    p.rho = m->c0;
    p.ks = m->c1;
    p.eta = m->p0;
    p.fdr_int = m->c2.z;
    p.ax = m->c2.x;
    p.ay = m->c2.y;
    p.tables = m->records;
    p.coat_at = m->coat;
    p.beckmann = material_beckmann(m);
    return p;
}

inline Plastic material_plastic(const Material* m) {
    Plastic p;
    p.rho = m->c0;
    p.ks = m->c1;
    p.eta = m->p0;
    p.ws = m->c2.x;
    p.fdr_int = m->c2.y;
    p.nonlinear = (m->flags & MAT_FLAG_NONLINEAR) != 0;
    return p;
}

inline GltfPbr material_gltf_pbr(const Material* m) { return gltf_pbr_make(m->c0, m->p0, m->p1); }

inline lv3 bsdf_eval(const Material* m, lv3 wo, lv3 wi) {
    lv3 f = v3_splat(LF(0.0f));
    li is = m->type == MAT_DIFFUSE;
    if (lany(is)) f = v3_sel(is, diffuse_eval(m, wo, wi), f);
    is = m->type == MAT_BLINN_PHONG;
    if (lany(is)) f = v3_sel(is, blinn_phong_eval(m, wo, wi), f);
    if (lany(material_is_wide(m->type))) {
        is = m->type == MAT_ROUGH_CONDUCTOR;
        if (lany(is)) {
            ConductorFresnel fr = material_conductor_fresnel(m);
            f = v3_sel(is, rough_conductor_eval(wo, wi, m->p0, m->p1, material_beckmann(m), &fr), f);
        }
        is = m->type == MAT_ROUGH_DIELECTRIC;
        if (lany(is)) f = v3_sel(is, rough_dielectric_eval(wo, wi, m->c2.x, m->c2.y, material_beckmann(m), m->p0, m->c0, m->c1), f);
        is = m->type == MAT_ROUGH_PLASTIC;
        if (lany(is)) {
            RoughPlastic p = material_rough_plastic(m);
            f = v3_sel(is, rough_plastic_eval(&p, wo, wi), f);
        }
        is = m->type == MAT_GLTF_PBR;
        if (lany(is)) {
            GltfPbr g = material_gltf_pbr(m);
            f = v3_sel(is, gltf_pbr_eval(&g, wo, wi), f);
        }
        is = m->type == MAT_PHONG;
        if (lany(is)) f = v3_sel(is, phong_eval(m, wo, wi), f);
        is = m->type == MAT_PLASTIC;
        if (lany(is)) {
            Plastic p = material_plastic(m);
            f = v3_sel(is, plastic_eval(&p, wo, wi), f);
        }
    }
    return f;
}

inline lf bsdf_pdf(const Material* m, lv3 wo, lv3 wi) {
    lf p = LF(0.0f);
    li is = m->type == MAT_DIFFUSE;
    if (lany(is)) p = is ? diffuse_pdf(m, wo, wi) : p;
    is = m->type == MAT_BLINN_PHONG;
    if (lany(is)) p = is ? blinn_phong_pdf(m, wo, wi) : p;
    if (lany(material_is_wide(m->type))) {
        is = m->type == MAT_ROUGH_CONDUCTOR;
        if (lany(is)) p = is ? rough_conductor_pdf(wo, wi, m->p0, m->p1, material_beckmann(m)) : p;
        is = m->type == MAT_ROUGH_DIELECTRIC;
        if (lany(is)) p = is ? rough_dielectric_pdf(wo, wi, m->c2.x, m->c2.y, material_beckmann(m), m->p0) : p;
        is = m->type == MAT_ROUGH_PLASTIC;
        if (lany(is)) {
            RoughPlastic rp = material_rough_plastic(m);
            p = is ? rough_plastic_pdf(&rp, wo, wi) : p;
        }
        is = m->type == MAT_GLTF_PBR;
        if (lany(is)) {
            GltfPbr g = material_gltf_pbr(m);
            p = is ? gltf_pbr_pdf(&g, wo, wi) : p;
        }
        is = m->type == MAT_PHONG;
        if (lany(is)) p = is ? phong_pdf(m, wo, wi) : p;
        is = m->type == MAT_PLASTIC;
        if (lany(is)) {
            Plastic pl = material_plastic(m);
            p = is ? plastic_pdf(&pl, wo, wi) : p;
        }
    }
    return p;
}

// eta_rel: n_t / n_i across the surface along -wo (dielectric only).
inline li bsdf_sample(const Material* m, lv3 wo, lf u_lobe, lv2 u, lf eta_rel, BsdfSample* s) {
    s->wi = s->weight = v3_splat(LF(0.0f));
    s->pdf = LF(0.0f);
    s->delta = LI(0);
    s->eta = LF(1.0f);
    li ok = LI(0);
    BsdfSample t;
    li is = m->type == MAT_DIFFUSE;
    if (lany(is)) {
        t = *s;
        li o = diffuse_sample(m, wo, u, &t);
        bsdf_sample_merge(s, &t, is);
        ok = is ? o : ok;
    }
    is = m->type == MAT_BLINN_PHONG;
    if (lany(is)) {
        t = *s;
        li o = blinn_phong_sample(m, wo, u_lobe, u, &t);
        bsdf_sample_merge(s, &t, is);
        ok = is ? o : ok;
    }
    is = m->type == MAT_MIRROR;
    if (lany(is)) {
        t = *s;
        li o = mirror_sample(m, wo, &t);
        bsdf_sample_merge(s, &t, is);
        ok = is ? o : ok;
    }
    is = m->type == MAT_CONDUCTOR;
    if (lany(is)) {
        t = *s;
        li o = conductor_sample(m, wo, &t);
        bsdf_sample_merge(s, &t, is);
        ok = is ? o : ok;
    }
    is = m->type == MAT_DIELECTRIC;
    if (lany(is)) {
        t = *s;
        li o = dielectric_sample(m, wo, u_lobe, eta_rel, &t);
        bsdf_sample_merge(s, &t, is);
        ok = is ? o : ok;
    }
    if (!lany(material_is_wide(m->type))) return ok;
    is = m->type == MAT_ROUGH_CONDUCTOR;
    if (lany(is)) {
        t = *s;
        ConductorFresnel fr = material_conductor_fresnel(m);
        li o = rough_conductor_sample(wo, u, m->p0, m->p1, material_beckmann(m), &fr, &t);
        bsdf_sample_merge(s, &t, is);
        ok = is ? o : ok;
    }
    is = m->type == MAT_ROUGH_DIELECTRIC;
    if (lany(is)) {
        t = *s;
        li o = rough_dielectric_sample(wo, u_lobe, u, m->c2.x, m->c2.y, material_beckmann(m), m->p0, m->c0, m->c1, &t);  // p0: oriented (material_orient)
        bsdf_sample_merge(s, &t, is);
        ok = is ? o : ok;
    }
    is = m->type == MAT_THIN_DIELECTRIC;
    if (lany(is)) {
        t = *s;
        li o = thin_dielectric_sample(wo, u_lobe, m->p0, m->c0, m->c1, &t);
        bsdf_sample_merge(s, &t, is);
        ok = is ? o : ok;
    }
    is = m->type == MAT_ROUGH_PLASTIC;
    if (lany(is)) {
        t = *s;
        RoughPlastic p = material_rough_plastic(m);
        li o = rough_plastic_sample(&p, wo, u_lobe, u, &t);
        bsdf_sample_merge(s, &t, is);
        ok = is ? o : ok;
    }
    is = m->type == MAT_GLTF_PBR;
    if (lany(is)) {
        t = *s;
        GltfPbr g = material_gltf_pbr(m);
        li o = gltf_pbr_sample(&g, wo, u_lobe, u, &t);
        bsdf_sample_merge(s, &t, is);
        ok = is ? o : ok;
    }
    is = m->type == MAT_PHONG;
    if (lany(is)) {
        t = *s;
        li o = phong_sample(m, wo, u_lobe, u, &t);
        bsdf_sample_merge(s, &t, is);
        ok = is ? o : ok;
    }
    is = m->type == MAT_PLASTIC;
    if (lany(is)) {
        t = *s;
        Plastic p = material_plastic(m);
        li o = plastic_sample(&p, wo, u_lobe, u, &t);
        bsdf_sample_merge(s, &t, is);
        ok = is ? o : ok;
    }
    return ok;
}

// The reflectance an AOV reports for a material (the first-hit "albedo").
inline lv3 material_albedo(const Material* m) {
    lv3 a = m->c0;
    a = v3_sel((m->type == MAT_BLINN_PHONG) | (m->type == MAT_PHONG), v3_add(m->c0, m->c1), a);
    a = v3_sel(m->type == MAT_CONDUCTOR, m->c2, a);
    li rc = m->type == MAT_ROUGH_CONDUCTOR;
    if (lany(rc)) {  // the reflectance at normal incidence
        ConductorFresnel fr = material_conductor_fresnel(m);
        a = v3_sel(rc, conductor_fresnel_eval(&fr, LF(1.0f)), a);
    }
    return a;
}

#endif
