// Ray queries for a packet of LANES rays (one per SIMD lane) against the
// geometry core's BVH8 (layout: geometry/bvh_layout.cl), for the path tracer.
//
// Two ways, picked per scene by the host (worker/integrators/path.py):
//   packet traversal  the packet visits a node once for all its rays: each child
//                     box is tested against all rays at once, a child is entered
//                     when any ray enters it (nearest first by the packet's
//                     smallest entry distance), and each triangle, parallelogram
//                     or sphere of a leaf is tested against all rays at once. On
//                     small scenes (the Cornell box: 18 parallelograms) this does
//                     the work of a near brute force with full SIMD lanes, however
//                     incoherent the rays are.
//   per-lane          each ray through the geometry core's own traversal
//                     (bvh_closest / bvh_occluded): for large scenes, where
//                     incoherent rays of a packet share few nodes.
// The triangle, parallelogram and sphere tests are the core's own text
// (MOELLER_TRUMBORE_DEFINE in geometry/triangle_intersector_moeller.cl,
// SPHERE_TEST_DEFINE in geometry/sphere_intersector.cl) instantiated with the roles
// of the lanes swapped: the same arithmetic per (ray, primitive) pair, so the same
// watertightness tolerance (TRI_TOL, and the parallelograms' closure slack), the
// same triangle reported for a parallelogram hit and the same "a ray leaving a
// sphere's surface does not hit it" rule.
// A packet whose traversal stack would overflow (pathological trees) finishes
// per lane. Vector lanes only (LANES > 1).
#ifndef INTEGRATORS_PACKET_TRACE_CL
#define INTEGRATORS_PACKET_TRACE_CL

#include "geometry/scene_intersect.cl"
#include "core/lanes.cl"

#ifndef PT_STACK   // overridable only to test the overflow path (tests/test_path_packets.py)
#define PT_STACK 48
#endif

typedef struct {
    lv3 o, d;
    lv3 inv;      // 1 / d (components below 1e-20 in magnitude replaced by +-1e-20)
    lf dsc;       // |d|_1
    lf dtol;      // |d|_1 TRI_TOL
    lf ddet;      // |d|_1 TRI_DET_EPS
    lf a, inva;   // d.d and 1 / d.d (spheres)
    lf time;      // the samples' times over the shutter, [0, 1): moving spheres
} PacketRays;

inline lf pt_safe_inv(lf x) {
    return 1.0f / (lf_abs(x) > 1.0e-20f ? x : (x < 0.0f ? LF(-1.0e-20f) : LF(1.0e-20f)));
}

inline PacketRays packet_rays(lv3 o, lv3 d) {
    PacketRays r;
    r.o = o;
    r.d = d;
    r.inv = v3(pt_safe_inv(d.x), pt_safe_inv(d.y), pt_safe_inv(d.z));
    lf dsc = lf_abs(d.x) + lf_abs(d.y) + lf_abs(d.z);
    r.dsc = dsc;
    r.dtol = dsc * TRI_TOL;
    r.ddet = dsc * TRI_DET_EPS;
    r.a = v3_dot(d, d);
    r.inva = r.a > 0.0f ? 1.0f / r.a : LF(0.0f);
    r.time = LF(0.0f);
    return r;
}

// Lanes that enter child c of node nb before tcur (tcur < 0: a lane that enters nothing).
inline li pt_box(__global const float* restrict nb, int c, const PacketRays* R, lf tcur, lf* tn_out) {
    const lf x0 = (nb[BVH_NODE_LO_X + c] - R->o.x) * R->inv.x, x1 = (nb[BVH_NODE_HI_X + c] - R->o.x) * R->inv.x;
    const lf y0 = (nb[BVH_NODE_LO_Y + c] - R->o.y) * R->inv.y, y1 = (nb[BVH_NODE_HI_Y + c] - R->o.y) * R->inv.y;
    const lf z0 = (nb[BVH_NODE_LO_Z + c] - R->o.z) * R->inv.z, z1 = (nb[BVH_NODE_HI_Z + c] - R->o.z) * R->inv.z;
    const lf tn = lf_max(lf_max(lf_min(x0, x1), lf_min(y0, y1)), lf_max(lf_min(z0, z1), LF(0.0f)));
    const lf tf = lf_min(lf_min(lf_max(x0, x1), lf_max(y0, y1)), lf_min(lf_max(z0, z1), tcur));
    *tn_out = tn;
    return tn <= tf * BVH_BOX_EXPAND;
}

// The packet instances of the core's tests (one text: geometry/triangle_intersector_moeller.cl,
// geometry/sphere_intersector.cl): primitive k of packet pk against every ray.
#define PT_LOAD(pk, k, row) ((pk)[(row) * GEOM_PACKET_W + (k)])
MOELLER_TRUMBORE_DEFINE(mt_rays, float, lf, lf, li, PT_LOAD, lf_as_li, li_as_lf, lf_abs)
SPHERE_TEST_DEFINE(sph_rays, float, lf, lf, li, PT_LOAD, lf_safe_sqrt, lf_min)

inline mt_raysHit pt_tri(__global const float* restrict pk, int k, const PacketRays* R, float esc) {
    return mt_rays_tri(pk, k, R->o.x, R->o.y, R->o.z, R->d.x, R->d.y, R->d.z, R->dtol, R->ddet, esc);
}

// tolk: TRI_TOL esc + dk of the parallelogram
inline mt_raysHit pt_par(__global const float* restrict pk, int k, const PacketRays* R, float esc, float tolk) {
    return mt_rays_par(pk, k, R->o.x, R->o.y, R->o.z, R->d.x, R->d.y, R->d.z, R->dsc, R->ddet, esc, tolk);
}

ELLIPSOID_TEST_DEFINE(ell_rays, lf, lf_abs, lf_safe_sqrt, lf_min)
MOVING_SPHERE_TEST_DEFINE(msp_rays, lf, lf_abs, lf_safe_sqrt, lf_min)
MOVING_TRIANGLE_TEST_DEFINE(mtr_rays, lf, lf_abs)
DISK_TEST_DEFINE(dsk_rays, lf)

// The hit distance of sphere k where a ray hits it (> 0), else <= 0; an ellipsoid (radius < 0)
// also gives its octahedral normal in *nu, *nv (0 for a sphere).
inline lf pt_sph(__global const float* restrict pk, int k, const PacketRays* R, lf* nu, lf* nv) {
    *nu = *nv = LF(0.0f);
    if (pk[SPH_RADIUS_ROW * GEOM_PACKET_W + k] < 0.0f) {
        __global const float* restrict e = ELL_RECORD(pk, k);
        if (e[ELL_KIND_ROW] == (float)LANE_MOVING_SPHERE)
            return msp_rays_hit(e, R->o.x, R->o.y, R->o.z, R->d.x, R->d.y, R->d.z, R->time, nu, nv);
        if (e[ELL_KIND_ROW] == (float)LANE_MOVING_TRIANGLE)  // (nu, nv): the barycentrics
            return mtr_rays_hit(e, R->o.x, R->o.y, R->o.z, R->d.x, R->d.y, R->d.z, R->time, nu, nv);
        if (e[ELL_KIND_ROW] == (float)LANE_DISK)  // (nu, nv): the barycentrics in its triangle
            return dsk_rays_hit(e, R->o.x, R->o.y, R->o.z, R->d.x, R->d.y, R->d.z, R->time, nu, nv);
        return ell_rays_hit(e, R->o.x, R->o.y, R->o.z, R->d.x, R->d.y, R->d.z, nu, nv);
    }
    const sph_raysQuadratic q = sph_rays_quadratic(pk, k, R->o.x, R->o.y, R->o.z, R->d.x, R->d.y, R->d.z, R->a, R->inva);
    const lf th = sph_rays_root(pk, k, &q, R->inva);
    return q.ok ? th : LF(-1.0f);
}

// Closest hits of the packet's rays with 0 < t < tcur (tcur < 0 in inactive
// lanes). The best hit is kept as (tnum, tden, unum, vnum) with t = tnum / tden,
// so that no division is needed per triangle; *tcur is kept at tnum / tden
// after each leaf. any: stop a lane at its first hit (tcur becomes -1 there).
// *hits_out: the lanes hit. Returns 0 if the stack would overflow
// (the caller then finishes per lane).
// (always inlined: `any` is a constant at each of its two calls)
inline __attribute__((always_inline)) int packet_traverse(__global const float* restrict nodes, __global const float* restrict prims, int root,
                           const PacketRays* R, lf* tcur, lf* tnum, lf* tden, lf* unum, lf* vnum, li* prim,
                           const int any, li* hits_out) {
    // working copies in registers (the pointers are written once, at the end)
    lf tc = *tcur, tnm = *tnum, tdn = *tden, unm = *unum, vnm = *vnum;
    li pr = *prim, hits = *hits_out;
    int status = 1;
    int stack[PT_STACK];   // entries: parent node * 8 + child slot (the child box is tested again when popped)
    int sp = 0;
    int ref = root;
    for (;;) {
        if (ref >= 0) {
            __global const float* restrict nb = nodes + (size_t)ref * BVH_NODE_FLOATS;
            __global const int* restrict chs = (__global const int*)(nb + BVH_CHILD_OFFSET);
            float keys[BVH_WIDE];
            int slots[BVH_WIDE];
            int n = 0;
            for (int c = 0; c < BVH_WIDE; ++c) {
                if (chs[c] == BVH_EMPTY_REF) continue;
                lf tn;
                const li enter = pt_box(nb, c, R, tc, &tn);
                if (!lany(enter)) continue;
                const float key = __builtin_reduce_min(enter ? tn : LF(RAY_TMAX_F));
                // insertion by key, nearest first (closest hit); slot order for any hit
                int i = n++;
                if (!any)
                    for (; i > 0 && keys[i - 1] > key; --i) {
                        keys[i] = keys[i - 1];
                        slots[i] = slots[i - 1];
                    }
                keys[i] = key;
                slots[i] = c;
            }
            if (n > 0) {
                if (sp + n - 1 > PT_STACK) {
                    status = 0;
                    break;
                }
                for (int i = n - 1; i >= 1; --i) stack[sp++] = ref * BVH_WIDE + slots[i];
                ref = chs[slots[0]];
                continue;
            }
        } else {
            const int code = ~ref;
            const int npk = LEAF_PACKETS(code);
            const int kind = LEAF_KIND(code);
            __global const float* restrict pk = LEAF_PRIMS(prims, code);
            if (kind == LEAF_TRI) {
                li found = LI(0);
                for (int p = 0; p < npk; ++p, pk += TRI_ROWS * GEOM_PACKET_W) {
                    __global const int* ids = (__global const int*)(pk + TRI_ID_ROW * GEOM_PACKET_W);
                    PkLanes escs;
                    escs.v = pk_edge_scales(pk);
                    for (int k = 0; k < GEOM_PACKET_W; ++k) {
                        if (k > 0 && ids[k] == ids[k - 1]) break;   // padding repeats the last triangle
                        const mt_raysHit h = pt_tri(pk, k, R, escs.a[k]);
                        li ok = h.ok;
                        const lf tt = h.tt, det = h.det, uu = h.uu, vv = h.vv;
                        if (any) {
                            ok &= tt < tc * det;
                            hits |= ok;
                            tc = ok ? LF(-1.0f) : tc;
                        } else {
                            // (no branch on ok: with incoherent rays it would be mispredicted often)
                            ok &= tt * tdn < tnm * det;
                            tnm = ok ? tt : tnm;
                            tdn = ok ? det : tdn;
                            unm = ok ? uu : unm;
                            vnm = ok ? vv : vnm;
                            pr = ok ? LI(ids[k]) : pr;
                            found |= ok;
                        }
                    }
                }
                if (!any && lany(found)) {
                    tc = found ? tnm / tdn : tc;
                    hits |= found;
                }
            } else if (kind == LEAF_PAR) {
                li found = LI(0);
                for (int p = 0; p < npk; ++p, pk += PAR_ROWS * GEOM_PACKET_W) {
                    __global const int* ida = (__global const int*)(pk + PAR_IDA_ROW * GEOM_PACKET_W);
                    __global const int* idb = (__global const int*)(pk + PAR_IDB_ROW * GEOM_PACKET_W);
                    PkLanes escs, tolks;
                    escs.v = pk_edge_scales(pk);
                    tolks.v = TRI_TOL * escs.v + PK_LOAD(pk, PAR_DK_ROW);
                    for (int k = 0; k < GEOM_PACKET_W; ++k) {
                        if (k > 0 && ida[k] == ida[k - 1]) break;   // padding repeats the last one
                        const mt_raysHit h = pt_par(pk, k, R, escs.a[k], tolks.a[k]);
                        li ok = h.ok;
                        const lf tt = h.tt, det = h.det, uu = h.uu, vv = h.vv;
                        if (any) {
                            ok &= tt < tc * det;
                            hits |= ok;
                            tc = ok ? LF(-1.0f) : tc;
                        } else {
                            // the triangle of the hit: a (u - v, v) if u >= v, else b (u, v - u)
                            ok &= tt * tdn < tnm * det;
                            const li isb = vv > uu;
                            tnm = ok ? tt : tnm;
                            tdn = ok ? det : tdn;
                            unm = ok ? (isb ? uu : uu - vv) : unm;
                            vnm = ok ? (isb ? vv - uu : vv) : vnm;
                            pr = ok ? (isb ? LI(idb[k]) : LI(ida[k])) : pr;
                            found |= ok;
                        }
                    }
                }
                if (!any && lany(found)) {
                    tc = found ? tnm / tdn : tc;
                    hits |= found;
                }
            } else {
                for (int p = 0; p < npk; ++p, pk += SPH_ROWS * GEOM_PACKET_W) {
                    __global const int* ids = (__global const int*)(pk + SPH_ID_ROW * GEOM_PACKET_W);
                    for (int k = 0; k < GEOM_PACKET_W; ++k) {
                        if (k > 0 && ids[k] == ids[k - 1]) break;
                        lf nu, nv;
                        const lf th = pt_sph(pk, k, R, &nu, &nv);
                        const li ok = (th > 0.0f) & (th < tc);
                        hits |= ok;
                        if (any) {
                            tc = ok ? LF(-1.0f) : tc;
                        } else {
                            tc = ok ? th : tc;
                            tnm = ok ? th : tnm;
                            tdn = ok ? LF(1.0f) : tdn;
                            unm = ok ? nu : unm;
                            vnm = ok ? nv : vnm;
                            // a moving triangle's or a disk's lane reports the triangle (its record's id)
                            const int id = pk[SPH_RADIUS_ROW * GEOM_PACKET_W + k] < 0.0f ? record_lane_prim(ELL_RECORD(pk, k), ids[k])
                                                                                         : -ids[k] - 1;
                            pr = ok ? LI(id) : pr;
                        }
                    }
                }
            }
            if (any && !lany(tc > 0.0f)) break;
        }
        // pop the next child that some ray still enters before its closest hit
        bool more = false;
        while (sp > 0) {
            const int e = stack[--sp];
            __global const float* restrict nb = nodes + (size_t)(e / BVH_WIDE) * BVH_NODE_FLOATS;
            lf tn;
            if (lany(pt_box(nb, e % BVH_WIDE, R, tc, &tn))) {
                ref = ((__global const int*)(nb + BVH_CHILD_OFFSET))[e % BVH_WIDE];
                more = true;
                break;
            }
        }
        if (!more) break;
    }
    *tcur = tc; *tnum = tnm; *tden = tdn; *unum = unm; *vnum = vnm; *prim = pr; *hits_out = hits;
    return status;
}

// Closest hit of each active lane's ray o + t d, 0 < t < tmax; returns the lanes
// hit and their (t, u, v, prim) as scene_intersect does. prim is 0 in lanes not hit.
// (Cut-out surfaces included. With -DGEOM_ALPHA_MASKS this is packet_closest_all and
// packet_closest, below, skips them; without, the program is the one it was before masks.)
#ifdef GEOM_ALPHA_MASKS
#define PT_CLOSEST packet_closest_all
#define PT_OCCLUDED packet_occluded_all
#else
#define PT_CLOSEST packet_closest
#define PT_OCCLUDED packet_occluded
#endif
inline li PT_CLOSEST(const SceneGeometry* g, int packet_mode, lv3 o, lv3 d, lf tmax, lf time, li active,
                         lf* t, lf* u, lf* v, li* prim) {
    *t = LF(RAY_TMAX_F);
    *u = *v = LF(0.0f);
    *prim = LI(0);
    li hit = LI(0);
    if (g->root == BVH_EMPTY_REF || !lany(active)) return hit;
    if (packet_mode) {
        PacketRays R = packet_rays(o, d);
        R.time = time;
        lf tcur = (active & (R.a > 0.0f) & (tmax > 0.0f)) ? tmax : LF(-1.0f);
        lf tnum = tcur, tden = LF(1.0f), unum = LF(0.0f), vnum = LF(0.0f);
        if (packet_traverse(g->nodes, g->prims, g->root, &R, &tcur, &tnum, &tden, &unum, &vnum, prim, 0, &hit)) {
            hit &= active;
            const lf inv = 1.0f / tden;
            *t = hit ? tnum * inv : *t;
            *u = hit ? unum * inv : LF(0.0f);
            *v = hit ? vnum * inv : LF(0.0f);
            *prim = hit ? *prim : LI(0);
            return hit;
        }
        *prim = LI(0);
        hit = LI(0);
    }
    // per lane
    lf_lanes ox, oy, oz, dx, dy, dz, tm, T, U, V, TS, IX, IY, IZ, A, IA;
    li_lanes P, H;
    ox.v = o.x; oy.v = o.y; oz.v = o.z; dx.v = d.x; dy.v = d.y; dz.v = d.z; tm.v = tmax; TS.v = time;
    // the walks' divisions for all lanes at once (bvh_ray_of: the same floats as one by one)
    IX.v = pt_safe_inv(d.x); IY.v = pt_safe_inv(d.y); IZ.v = pt_safe_inv(d.z);
    A.v = d.x * d.x + d.y * d.y + d.z * d.z;
    IA.v = A.v > 0.0f ? 1.0f / A.v : LF(0.0f);
    T.v = *t; U.v = *u; V.v = *v; P.v = *prim; H.v = hit;
    // Two walks in flight (geometry/bvh_traverse.cl's BvhWalk), their steps interleaved: while
    // one waits for a node or leaf packet from memory the other computes. A walk that ends
    // hands its slot to the next active lane.
    int todo = lane_bits(active);
    BvhWalk w0, w1;
    int l0 = 0, l1 = 0;
    bool go0 = false, go1 = false;
    for (;;) {
        while (!go0 && todo) {
            l0 = __builtin_ctz(todo);
            todo &= todo - 1;
            BvhRay R = bvh_ray_of((float3)(ox.a[l0], oy.a[l0], oz.a[l0]), (float3)(dx.a[l0], dy.a[l0], dz.a[l0]),
                                  IX.a[l0], IY.a[l0], IZ.a[l0], A.a[l0], IA.a[l0]);
            R.time = TS.a[l0];
            go0 = bvh_walk_begin_ray(&w0, g->root, &R, tm.a[l0]);
        }
        while (!go1 && todo) {
            l1 = __builtin_ctz(todo);
            todo &= todo - 1;
            BvhRay R = bvh_ray_of((float3)(ox.a[l1], oy.a[l1], oz.a[l1]), (float3)(dx.a[l1], dy.a[l1], dz.a[l1]),
                                  IX.a[l1], IY.a[l1], IZ.a[l1], A.a[l1], IA.a[l1]);
            R.time = TS.a[l1];
            go1 = bvh_walk_begin_ray(&w1, g->root, &R, tm.a[l1]);
        }
        if (!go0 && !go1) break;
        if (go0 && !(go0 = bvh_walk_step(g->nodes, g->prims, &w0)) && w0.found) {
            T.a[l0] = w0.tcur; U.a[l0] = w0.hu; V.a[l0] = w0.hv; P.a[l0] = w0.prim; H.a[l0] = -1;
        }
        if (go1 && !(go1 = bvh_walk_step(g->nodes, g->prims, &w1)) && w1.found) {
            T.a[l1] = w1.tcur; U.a[l1] = w1.hu; V.a[l1] = w1.hv; P.a[l1] = w1.prim; H.a[l1] = -1;
        }
    }
    *t = T.v; *u = U.v; *v = V.v; *prim = P.v;
    return H.v;
}

// Lanes whose ray o + t d hits anything with 0 < t < tmax (only active lanes).
// (Cut-out surfaces included: as packet_closest.)
inline li PT_OCCLUDED(const SceneGeometry* g, int packet_mode, lv3 o, lv3 d, lf tmax, lf time, li active) {
    li occ = LI(0);
    if (g->root == BVH_EMPTY_REF || !lany(active)) return occ;
    if (packet_mode) {
        PacketRays R = packet_rays(o, d);
        R.time = time;
        lf tcur = (active & (R.a > 0.0f) & (tmax > 0.0f)) ? tmax : LF(-1.0f);
        lf tnum = LF(0.0f), tden = LF(1.0f), unum = LF(0.0f), vnum = LF(0.0f);
        li prim = LI(0);
        if (packet_traverse(g->nodes, g->prims, g->root, &R, &tcur, &tnum, &tden, &unum, &vnum, &prim, 1, &occ))
            return occ & active;
        occ = LI(0);
    }
    lf_lanes ox, oy, oz, dx, dy, dz, tm, TS;
    li_lanes O;
    ox.v = o.x; oy.v = o.y; oz.v = o.z; dx.v = d.x; dy.v = d.y; dz.v = d.z; tm.v = tmax; TS.v = time;
    O.v = occ;
    // the walks' divisions for all lanes at once (bvh_ray_of)
    lf_lanes IX, IY, IZ, DD, IA;
    IX.v = pt_safe_inv(d.x); IY.v = pt_safe_inv(d.y); IZ.v = pt_safe_inv(d.z);
    DD.v = d.x * d.x + d.y * d.y + d.z * d.z;
    IA.v = DD.v > 0.0f ? 1.0f / DD.v : LF(0.0f);
    BvhCount unused;
    for (int bits = lane_bits(active); bits; bits &= bits - 1) {
        const int l = __builtin_ctz(bits);
        BvhRay R = bvh_ray_of((float3)(ox.a[l], oy.a[l], oz.a[l]), (float3)(dx.a[l], dy.a[l], dz.a[l]), IX.a[l], IY.a[l],
                              IZ.a[l], DD.a[l], IA.a[l]);
        R.time = TS.a[l];
        if (bvh_occluded_ray(g->nodes, g->prims, g->root, &R, tm.a[l], &unused)) O.a[l] = -1;
    }
    return O.v;
}

#ifdef GEOM_ALPHA_MASKS
// The lanes of `hit` whose hit is cut out (geometry/alpha_mask.cl), tested lane by lane.
inline li packet_cut(const SceneGeometry* g, lv3 o, lv3 d, lf t, lf u, lf v, li prim, li hit) {
    const lv3 p = v3_madd(o, d, t);
    lf_lanes px, py, pz, U, V;
    li_lanes P, H, C;
    px.v = p.x; py.v = p.y; pz.v = p.z; U.v = u; V.v = v; P.v = prim; H.v = hit;
    C.v = LI(0);
    for (int l = 0; l < LANES; ++l)
        if (H.a[l] && alpha_cut(g->masks, g->n_triangles, g->n_spheres, P.a[l], U.a[l], V.a[l], (float3)(px.a[l], py.a[l], pz.a[l])))
            C.a[l] = -1;
    return C.v;
}

// packet_closest_all without the cut-out hits: a lane whose hit is cut out traces again
// from just past it (geometry/alpha_mask.cl: at most ALPHA_MAX_LAYERS passes).
inline li packet_closest(const SceneGeometry* g, int packet_mode, lv3 o, lv3 d, lf tmax, lf time, li active,
                         lf* t, lf* u, lf* v, li* prim) {
    li hit = packet_closest_all(g, packet_mode, o, d, tmax, time, active, t, u, v, prim);
    li redo = packet_cut(g, o, d, *t, *u, *v, *prim, hit);
    for (int layer = 1; layer < ALPHA_MAX_LAYERS && lany(redo); ++layer) {
        // the step past the hit: scene_data.cl's origin offset, over |d|
        const lf m = v3_max3(v3_abs(v3_madd(o, d, *t)));
        const lf t0 = *t + 2.0e-5f * (1.0f + m) / lf_sqrt(v3_dot(d, d));
        const li go = redo & (t0 < tmax);
        lf t2, u2, v2;
        li p2;
        const li h2 = go & packet_closest_all(g, packet_mode, v3_madd(o, d, t0), d, tmax - t0, time, go, &t2, &u2, &v2, &p2);
        *t = redo ? (h2 ? t0 + t2 : LF(RAY_TMAX_F)) : *t;
        *u = redo ? (h2 ? u2 : LF(0.0f)) : *u;
        *v = redo ? (h2 ? v2 : LF(0.0f)) : *v;
        *prim = redo ? (h2 ? p2 : LI(0)) : *prim;
        hit = redo ? h2 : hit;
        redo = packet_cut(g, o, d, *t, *u, *v, *prim, h2);
    }
    hit &= !redo;  // more cut-out layers than ALPHA_MAX_LAYERS: taken to pass
    *prim = hit ? *prim : LI(0);
    return hit;
}

// packet_occluded_all without the cut-out hits (an occluded lane asks again for its
// closest opaque hit).
inline li packet_occluded(const SceneGeometry* g, int packet_mode, lv3 o, lv3 d, lf tmax, lf time, li active) {
    li occ = packet_occluded_all(g, packet_mode, o, d, tmax, time, active);
    if (lany(occ)) {
        lf t, u, v;
        li prim;
        occ = packet_closest(g, packet_mode, o, d, tmax, time, occ, &t, &u, &v, &prim);
    }
    return occ;
}
#endif

#endif
