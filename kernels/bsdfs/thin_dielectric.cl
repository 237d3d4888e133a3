// Thin dielectric: a smooth pane of index eta (relative to the surrounding
// medium) and negligible thickness, e.g. a window. Light reflects off the front
// face or passes both faces, bouncing inside in between; summing the series of
// internal reflections (pbrt-v4 section 14.3.1 "ThinDielectricBxDF"; Mitsuba's
// thindielectric), with R = F_dielectric(|cos theta|, eta) and T = 1 - R:
//   R' = R + T^2 R / (1 - R^2),   T' = 1 - R'
// The pane displaces nothing: transmission continues straight through, wi = -wo,
// with no 1/eta^2 (light leaves into the medium it came from). Both lobes are
// deltas: sample() reflects with probability R' and transmits with T', so the
// weight is the tint (tint_r for reflection, tint_t for transmission) and pdf is
// the lobe's discrete probability; eval and pdf of any pair of directions are 0.
//
// Included by bsdfs/bsdf.cl (after BsdfSample); lane-generic, local frame, wo on either side.
#ifndef BSDFS_THIN_DIELECTRIC_CL
#define BSDFS_THIN_DIELECTRIC_CL

#include "bsdfs/fresnel.cl"

// R' of the pane at |cos theta| = cos_i.
inline lf thin_dielectric_reflectance(lf cos_i, lf eta) {
    lf cos_t;
    lf R = fresnel_dielectric(cos_i, eta, &cos_t);
    lf T = 1.0f - R;
    return R < 1.0f ? R + T * T * R / (1.0f - R * R) : LF(1.0f);
}

inline li thin_dielectric_sample(lv3 wo, lf u_lobe, lf eta, lv3 tint_r, lv3 tint_t, BsdfSample* s) {
    lf R = thin_dielectric_reflectance(lf_abs(wo.z), eta);
    li refl = u_lobe < R;
    s->wi = v3_sel(refl, v3(-wo.x, -wo.y, wo.z), v3_neg(wo));
    s->weight = v3_sel(refl, tint_r, tint_t);
    s->pdf = refl ? R : 1.0f - R;
    s->delta = LMASK(1);
    s->eta = LF(1.0f);
    return (wo.z != 0.0f) & (s->pdf > 0.0f);
}

#endif
