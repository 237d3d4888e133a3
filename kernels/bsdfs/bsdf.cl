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
//   m[0] = (type, flags, p0, p1)   flags bit 0: two-sided
//   m[1], m[2], m[3] = RGB parameters (see each material's file)
#ifndef BSDFS_BSDF_CL
#define BSDFS_BSDF_CL

#include "core/lanes.cl"
#include "sampling/warp.cl"

// MAT_* codes, MAT_FLAG_* and the material record: kernels/layout/materials.py.

typedef struct {
    li type;
    li flags;
    lf p0;     // exponent (blinn_phong), ior (dielectric)
    lf p1;
    lv3 c0;    // reflectance / kd / eta / tint
    lv3 c1;    // ks / k
    lv3 c2;    // tint (conductor)
} Material;

// The record of material `index` (per lane). c1 and c2 are loaded only where a
// lane's material uses them (Blinn-Phong, conductor); elsewhere they are 0.
// table: the materials by field (scene_data.cl's lane tables), or 0: gathers from mats.
inline Material material_load_from(__global const float4* mats, __global const float* table, li index) {
    Material m;
    if (table) {
        m.type = lf_to_li(lane_table(table + (LT_MAT_TYPE - LT_MAT) * LANE_TABLE_W, index));
        m.flags = lf_to_li(lane_table(table + (LT_MAT_FLAGS - LT_MAT) * LANE_TABLE_W, index));
        m.p0 = lane_table(table + (LT_MAT_P0 - LT_MAT) * LANE_TABLE_W, index);
        m.p1 = lane_table(table + (LT_MAT_P1 - LT_MAT) * LANE_TABLE_W, index);
        m.c0 = lane_table3(table + (LT_MAT_C0 - LT_MAT) * LANE_TABLE_W, index);
        m.c1 = m.c2 = v3_splat(LF(0.0f));
        if (lany((m.type == MAT_BLINN_PHONG) | (m.type == MAT_CONDUCTOR))) {
            m.c1 = lane_table3(table + (LT_MAT_C1 - LT_MAT) * LANE_TABLE_W, index);
            m.c2 = lane_table3(table + (LT_MAT_C2 - LT_MAT) * LANE_TABLE_W, index);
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
    if (lany((m.type == MAT_BLINN_PHONG) | (m.type == MAT_CONDUCTOR))) {
        m.c1 = gather_f3(mats, base + MAT_REC_C1 / 4);
        m.c2 = gather_f3(mats, base + MAT_REC_C2 / 4);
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
    return (m->type == MAT_MIRROR) | (m->type == MAT_CONDUCTOR) | (m->type == MAT_DIELECTRIC);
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

inline lv3 bsdf_eval(const Material* m, lv3 wo, lv3 wi) {
    lv3 f = v3_splat(LF(0.0f));
    li is = m->type == MAT_DIFFUSE;
    if (lany(is)) f = v3_sel(is, diffuse_eval(m, wo, wi), f);
    is = m->type == MAT_BLINN_PHONG;
    if (lany(is)) f = v3_sel(is, blinn_phong_eval(m, wo, wi), f);
    return f;
}

inline lf bsdf_pdf(const Material* m, lv3 wo, lv3 wi) {
    lf p = LF(0.0f);
    li is = m->type == MAT_DIFFUSE;
    if (lany(is)) p = is ? diffuse_pdf(m, wo, wi) : p;
    is = m->type == MAT_BLINN_PHONG;
    if (lany(is)) p = is ? blinn_phong_pdf(m, wo, wi) : p;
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
    return ok;
}

// The reflectance an AOV reports for a material (the first-hit "albedo").
inline lv3 material_albedo(const Material* m) {
    lv3 a = m->c0;
    a = v3_sel(m->type == MAT_BLINN_PHONG, v3_add(m->c0, m->c1), a);
    a = v3_sel(m->type == MAT_CONDUCTOR, m->c2, a);
    return a;
}

#endif
