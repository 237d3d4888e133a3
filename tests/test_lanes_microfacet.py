"""The 16-lane instance of the new lane-generic code returns what the scalar instance does.

The chi-square tests (test_microfacet.py, test_envmap_sampling.py,
test_cameras_lens.py) check the scalar build; the path tracer will run these
functions on 16-lane packets whose lanes take different branches (reflect or
refract, specular or diffuse lobe, Fresnel mode, above or below the surface). Here
both builds evaluate the same inputs: GGX and Beckmann visible normals (all lanes, and
mixed packets of both distributions), every new BSDF's
sample / eval / pdf, the envmap's sample and pdf, the thin lens, the
orthographic camera and the concentric disk, built with the path tracer's options (-cl-mad-enable).
"""

from __future__ import annotations

import numpy as np
import pytest

import kernels
from worker.envmap_distribution import build
from worker.fresnel_diffuse import diffuse_fresnel_reflectance

LANE_KERNEL = r"""
#include "bsdfs/bsdf.cl"
#include "bsdfs/microfacet.cl"
#include "bsdfs/rough_conductor.cl"
#include "bsdfs/rough_dielectric.cl"
#include "bsdfs/thin_dielectric.cl"
#include "bsdfs/rough_plastic.cl"
#include "bsdfs/gltf_pbr.cl"
#include "lights/envmap.cl"
#include "camera/thin_lens.cl"
#include "camera/orthographic.cl"

#define NV 76

__kernel void lanes_k(float4 wo4, float ax, float ay, int beckmann_lanes, __global const float4* u4, int n,
                      int env_w, int env_h, __global const float* mc, __global const float* cc, __global const float* pd,
                      __global float4* out) {
    const int base = get_global_id(0) * LANES;
    if (base >= n) return;
    lf_lanes a, b, c, e;
    for (int l = 0; l < LANES; ++l) {
        const float4 u = u4[min(base + l, n - 1)];
        a.a[l] = u.x; b.a[l] = u.y; c.a[l] = u.z; e.a[l] = u.w;
    }
    const lv2 u = v2(a.v, b.v);
    const lf ul = c.v;
    // wo per lane: above the surface mostly, below for a quarter of the lanes (the dielectrics take both)
    lv3 wo = square_to_uniform_hemisphere(v2(0.05f + 0.9f * e.v, c.v));
    const lv3 wo_up = wo;
    wo = v3_sel(e.v < 0.25f, v3(wo.x, wo.y, -wo.z), wo);
    const lv3 wi = square_to_uniform_sphere(v2(b.v, a.v));
    const lf AX = LF(ax), AY = LF(ay);
    // the distribution per lane (beckmann_lanes: 0 none, 1 every other lane, 2 all): the switch's mixed packets
    const li BK = beckmann_lanes == 2 ? LI(-1) : (beckmann_lanes == 1 ? b.v > 0.5f : LI(0));

    const lv3 h = microfacet_sample_visible(wo_up, u, AX, AY, BK);
    const lf hp = microfacet_visible_pdf(wo_up, h, AX, AY, BK);

    ConductorFresnel fr;
    fr.mode = e.v < 0.5f ? LI(CONDUCTOR_FRESNEL_IOR) : LI(CONDUCTOR_FRESNEL_F82);
    fr.c0 = v3_sel(fr.mode == CONDUCTOR_FRESNEL_IOR, v3(LF(0.14f), LF(0.37f), LF(1.44f)), v3(LF(0.9f), LF(0.6f), LF(0.3f)));
    fr.c1 = v3_sel(fr.mode == CONDUCTOR_FRESNEL_IOR, v3(LF(3.98f), LF(2.38f), LF(1.60f)), v3(LF(0.8f), LF(0.9f), LF(1.0f)));
    fr.scale = v3_splat(LF(1.0f));
    BsdfSample cs, ds, ps, gs, ts;
    const li cok = rough_conductor_sample(wo_up, u, AX, AY, BK, &fr, &cs);
    const lv3 cf = rough_conductor_eval(wo_up, wi, AX, AY, BK, &fr);
    const lf cp = rough_conductor_pdf(wo_up, wi, AX, AY, BK);

    const lv3 one = v3_splat(LF(1.0f));
    const li dok = rough_dielectric_sample(wo, ul, u, AX, AY, BK, LF(1.5f), one, one, &ds);
    const lv3 df = rough_dielectric_eval(wo, wi, AX, AY, BK, LF(1.5f), one, one);
    const lf dp = rough_dielectric_pdf(wo, wi, AX, AY, BK, LF(1.5f));

    RoughPlastic rp;
    rp.rho = v3(LF(0.7f), LF(0.3f), LF(0.1f)); rp.ks = one; rp.eta = LF(1.5f); rp.fdr_int = LF(FDR_INT);
    rp.ax = AX; rp.ay = AY; rp.beckmann = BK;
    rp.tables = mc; rp.coat_at = LI(0);  // the smooth coat (tests/test_rough_coat.py tests the tables)
    const li pok = rough_plastic_sample(&rp, wo_up, ul, u, &ps);
    const lv3 pf = rough_plastic_eval(&rp, wo_up, wi);
    const lf pp = rough_plastic_pdf(&rp, wo_up, wi);

    GltfPbr g = gltf_pbr_make(v3(LF(0.9f), LF(0.5f), LF(0.2f)), e.v, LF(0.5f) + 0.4f * a.v);
    const li gok = gltf_pbr_sample(&g, wo_up, ul, u, &gs);
    const lv3 gf = gltf_pbr_eval(&g, wo_up, wi);
    const lf gp = gltf_pbr_pdf(&g, wo_up, wi);

    const li tok = thin_dielectric_sample(wo, ul, LF(1.5f), one, v3_splat(LF(0.5f)), &ts);

    Envmap env;
    env.r0 = (float3)(0.8f, 0.6f, 0.0f); env.r1 = (float3)(-0.6f, 0.8f, 0.0f); env.r2 = (float3)(0.0f, 0.0f, 1.0f);
    env.width = env_w; env.height = env_h; env.marginal_cdf = mc; env.conditional_cdf = cc; env.pdf = pd;
    lv2 euv;
    lf epdf;
    const lv3 ed = envmap_sample(&env, u, &euv, &epdf);
    const lf epdf2 = envmap_pdf(&env, wi);

    ThinLensCamera tl = thin_lens_make((float4)(0.5f, 1.0f, 4.0f, 0.0f), (float4)(0.6f, 0.0f, 0.0f, 0.0f),
                                       (float4)(0.0f, 0.45f, 0.0f, 0.0f), (float4)(0.0f, 0.0f, -1.0f, 0.0f), 64, 48, 0.2f, 3.0f);
    lv3 lo;
    const lv3 ld = thin_lens_ray(&tl, v2(64.0f * a.v, 48.0f * e.v), v2(b.v, c.v), &lo);
    OrthoCamera oc = orthographic_make((float4)(0.5f, 1.0f, 4.0f, 0.0f), (float4)(1.0f, 0.0f, 0.0f, 0.0f),
                                       (float4)(0.0f, 1.0f, 0.0f, 0.0f), (float4)(0.0f, 0.0f, -1.0f, 0.0f), 64, 48, 4.0f, 3.0f);
    lv3 oo;
    const lv3 od = orthographic_ray(&oc, v2(64.0f * a.v, 48.0f * e.v), &oo);
    const lv2 cd = square_to_disk_concentric(u);

#define M(x) ((x) ? LF(1.0f) : LF(0.0f))
    const lf vals[NV] = {
        h.x, h.y, h.z, hp,
        M(cok), cs.wi.x, cs.wi.y, cs.wi.z, cs.weight.x, cs.weight.y, cs.weight.z, cs.pdf, cf.x, cf.y, cf.z, cp,
        M(dok), ds.wi.x, ds.wi.y, ds.wi.z, ds.weight.x, ds.weight.y, ds.weight.z, ds.pdf, df.x, df.y, df.z, dp, ds.eta,
        M(pok), ps.wi.x, ps.wi.y, ps.wi.z, ps.weight.x, ps.weight.y, ps.weight.z, ps.pdf, pf.x, pf.y, pf.z, pp,
        M(gok), gs.wi.x, gs.wi.y, gs.wi.z, gs.weight.x, gs.weight.y, gs.weight.z, gs.pdf, gf.x, gf.y, gf.z, gp,
        M(tok), ts.wi.x, ts.wi.y, ts.wi.z, ts.weight.x, ts.pdf,
        ed.x, ed.y, ed.z, epdf, euv.x, euv.y, epdf2,
        lo.x, lo.y, lo.z, ld.x, ld.y, ld.z, oo.x, oo.y, oo.z, od.z, cd.x, cd.y};
    lf_lanes r[NV];
    for (int k = 0; k < NV; ++k) r[k].v = vals[k];
    for (int l = 0; l < LANES; ++l)
        if (base + l < n)
            for (int k = 0; k < NV / 4; ++k)
                out[(base + l) * (NV / 4) + k] = (float4)(r[4 * k].a[l], r[4 * k + 1].a[l], r[4 * k + 2].a[l], r[4 * k + 3].a[l]);
}
"""
NV = 76


@pytest.mark.parametrize("ax,ay,beckmann_lanes", [(0.3, 0.3, 0), (0.08, 0.5, 0), (0.3, 0.3, 1), (0.08, 0.5, 2)])
def test_sixteen_lanes_compute_what_one_lane_does(device, ax, ay, beckmann_lanes):
    import pyopencl as cl

    mf = cl.mem_flags
    buf = lambda a: cl.Buffer(device.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a, np.float32))
    n = 16 * 64
    rng = np.random.default_rng(21)
    u = rng.random((n, 4)).astype(np.float32)
    img = 0.1 + rng.random((6, 12, 3))
    img[2, 3] = 30.0
    dist = build(img)
    prelude = f"#define FDR_INT {diffuse_fresnel_reflectance(1 / 1.5):.8f}f\n"
    outs = []
    for lanes in (1, 16):
        prog = device.program(kernels.source_from_text(LANE_KERNEL, f"#define LANES {lanes}\n" + prelude), ("-cl-mad-enable",))
        out = cl.Buffer(device.ctx, mf.WRITE_ONLY, 4 * NV * n)
        cl.Kernel(prog, "lanes_k")(
            device.queue,
            (device.global_size(-(-n // lanes)),),
            (device.local_size,),
            np.zeros(4, np.float32),
            np.float32(ax),
            np.float32(ay),
            np.int32(beckmann_lanes),
            buf(u),
            np.int32(n),
            np.int32(dist.width),
            np.int32(dist.height),
            buf(dist.marginal_cdf),
            buf(dist.conditional_cdf),
            buf(dist.pdf),
            out,
        )
        res = np.empty((n, NV), np.float32)
        cl.enqueue_copy(device.queue, res, out)
        outs.append(res)
    scalar, packet = outs
    assert np.all(np.isfinite(scalar))
    # the lanes took different branches: some samples failed, some refracted, some reflected
    assert 0 < scalar[:, 16].mean() < 1 and np.any(scalar[:, 28] != 1.0) and np.any(scalar[:, 28] == 1.0)
    np.testing.assert_allclose(packet, scalar, rtol=5e-5, atol=5e-6)
