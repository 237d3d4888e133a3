// The glTF 2.0 metallic-roughness material (the core model of the KHR glTF 2.0
// specification, Appendix B "BRDF Implementation", B.3):
//
//   alpha  = roughness^2
//   c_diff = lerp(base_colour, black, metallic)
//   f0     = lerp(0.04, base_colour, metallic)
//   F      = f0 + (1 - f0) (1 - |V.H|)^5                      (Schlick)
//   f_diffuse  = (1 - F) c_diff / pi
//   f_specular = F D(H) G(L, V) / (4 |N.L| |N.V|)
//   f = f_diffuse + f_specular
//
// with D the isotropic GGX (Trowbridge-Reitz) distribution and G the separable
// Smith form the specification gives, G = G1(L) G1(V) (B.3.2; its G1 is
// microfacet.cl's 1 / (1 + Lambda)). This is the specification's "fresnel_mix"
// of a diffuse and a specular lobe written out as B.3.5 does (the (1 - F) of the
// diffuse lobe uses the same F as the specular); V = wo, L = wi, H their half vector.
// An anisotropic alpha (KHR_materials_anisotropy) may be passed as ax != ay.
//
// Sampling picks the specular lobe with probability
//   p_s = lum(Fo) / (lum(Fo) + lum((1 - Fo) c_diff)),  Fo = Schlick(f0, wo.z)
// (the lobes' albedos, roughly), draws visible normals for it and the cosine
// hemisphere otherwise; pdf is the mixture.
//
// Included by bsdfs/bsdf.cl (after BsdfSample); lane-generic, local frame, wo.z > 0.
#ifndef BSDFS_GLTF_PBR_CL
#define BSDFS_GLTF_PBR_CL

#include "bsdfs/microfacet.cl"
#include "sampling/warp.cl"

#define GLTF_DIELECTRIC_F0 0.04f

typedef struct {
    lv3 c_diff;   // diffuse colour: base_colour (1 - metallic)
    lv3 f0;       // 0.04 (1 - metallic) + base_colour metallic
    lf ax, ay;    // GGX alpha (roughness^2)
} GltfPbr;

inline GltfPbr gltf_pbr_make(lv3 base_colour, lf metallic, lf roughness) {
    GltfPbr g;
    lf m = metallic, d = 1.0f - metallic;
    g.c_diff = v3_scale(base_colour, d);
    g.f0 = v3(GLTF_DIELECTRIC_F0 * d + base_colour.x * m, GLTF_DIELECTRIC_F0 * d + base_colour.y * m,
              GLTF_DIELECTRIC_F0 * d + base_colour.z * m);
    g.ax = g.ay = ggx_alpha_from_roughness(roughness);
    return g;
}

inline lf gltf_pbr_spec_prob(const GltfPbr* g, lv3 wo) {
    lv3 Fo = fresnel_schlick(g->f0, lf_max(wo.z, LF(0.0f)));
    lf s = v3_luminance(Fo);
    lf d = v3_luminance(v3(g->c_diff.x * (1.0f - Fo.x), g->c_diff.y * (1.0f - Fo.y), g->c_diff.z * (1.0f - Fo.z)));
    return (s + d) > 0.0f ? s / (s + d) : LF(1.0f);
}

inline lv3 gltf_pbr_eval(const GltfPbr* g, lv3 wo, lv3 wi) {
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f);
    lv3 h = v3_add(wo, wi);
    lf hl = v3_dot(h, h);
    ok = ok & (hl > 0.0f);
    h = v3_scale(h, lf_rsqrt(ok ? hl : LF(1.0f)));
    lv3 F = fresnel_schlick(g->f0, lf_abs(v3_dot(wo, h)));
    lf spec = ggx_D(h, g->ax, g->ay) * ggx_G2_separable(wo, wi, g->ax, g->ay) / (4.0f * wo.z);
    lf dk = wi.z * INV_PI_F;
    lv3 f = v3((1.0f - F.x) * g->c_diff.x * dk + F.x * spec, (1.0f - F.y) * g->c_diff.y * dk + F.y * spec,
               (1.0f - F.z) * g->c_diff.z * dk + F.z * spec);
    return v3_sel(ok, f, v3_splat(LF(0.0f)));
}

inline lf gltf_pbr_pdf(const GltfPbr* g, lv3 wo, lv3 wi) {
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f);
    lf ps = gltf_pbr_spec_prob(g, wo);
    lv3 h = v3_add(wo, wi);
    lf hl = v3_dot(h, h);
    ok = ok & (hl > 0.0f);
    h = v3_scale(h, lf_rsqrt(ok ? hl : LF(1.0f)));
    lf spec = ggx_G1(wo, g->ax, g->ay) * ggx_D(h, g->ax, g->ay) / (4.0f * wo.z);
    return ok ? ps * spec + (1.0f - ps) * wi.z * INV_PI_F : LF(0.0f);
}

inline li gltf_pbr_sample(const GltfPbr* g, lv3 wo, lf u_lobe, lv2 u, BsdfSample* s) {
    lf ps = gltf_pbr_spec_prob(g, wo);
    li spec = u_lobe < ps;
    lv3 wi = v3_splat(LF(0.0f));
    if (lany(spec)) {
        lv3 h = ggx_sample_visible(wo, u, g->ax, g->ay);
        wi = v3_sub(v3_scale(h, 2.0f * v3_dot(wo, h)), wo);
    }
    if (!lall(spec)) wi = v3_sel(spec, wi, square_to_cosine_hemisphere(u));
    s->wi = wi;
    s->pdf = gltf_pbr_pdf(g, wo, wi);
    li ok = (wo.z > 0.0f) & (wi.z > 0.0f) & (s->pdf > 0.0f);
    s->pdf = ok ? s->pdf : LF(0.0f);
    s->weight = v3_scale(gltf_pbr_eval(g, wo, wi), ok ? 1.0f / s->pdf : LF(0.0f));
    s->delta = LI(0);
    s->eta = LF(1.0f);
    return ok;
}

#endif
