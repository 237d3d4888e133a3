// Traversal of the 8-wide BVH (layout: geometry/bvh_layout.cl), one ray per
// work-item, SIMD across the 8 children of a node (float8) and across the
// triangles/parallelograms/spheres of a leaf packet (float8 by default).
//
// Closest hit: the children a ray enters are visited nearest first (keys =
// entry distance bits with the child slot in the low 3 bits; two children are
// compared directly, more are sorted by a bitonic network on int8); the others
// go on the stack with their key and are skipped when popped beyond the
// closest hit so far.
// Any hit: the entered leaves first, then the inner nodes, each in slot order
// (sorting by distance was measured slower for shadow rays; leaves first +3-11 %
// on shadow rays, docs/benchmarks.md), the first hit ends the traversal.
// When two or more children are entered, all of them are prefetched
// (__builtin_prefetch) so that their cache misses overlap: +20 % on incoherent
// rays over 1M triangles.
//
// The private stack has BVH_STACK entries and cannot overflow: a node pushes
// all its other entered children only while the stack stays at or below
// BVH_PUSH_LIMIT; past it, it pushes one "revisit" entry (the node itself with
// the key of the child taken, meaning "only the children after that key"). So
// the stack never holds more than BVH_PUSH_LIMIT + depth entries, and the
// builder keeps the wide tree at most BVH_STACK - BVH_PUSH_LIMIT = 40 levels deep.
#ifndef GEOMETRY_BVH_TRAVERSE_CL
#define GEOMETRY_BVH_TRAVERSE_CL

#include "core/ray.cl"
#include "geometry/bvh_layout.cl"
#include "geometry/triangle_intersector_moeller.cl"
#include "geometry/parallelogram_intersector.cl"
#include "geometry/sphere_intersector.cl"

#define BVH_STACK 64
#ifndef BVH_PUSH_LIMIT  // overridable only to test the overflow path (tests/test_bvh.py)
#define BVH_PUSH_LIMIT 24
#endif
#define BVH_REVISIT 0x40000000
// Slab tests are widened by this factor (a few ulps of the rounding of t) so
// that a ray through a box's face, edge or corner is never culled.
#define BVH_BOX_EXPAND 1.000002f
#define BVH_LANES ((int8)(0, 1, 2, 3, 4, 5, 6, 7))
#define BVH_KEY_MISS 0x7FFFFFFF
#define BVH_KEY_DIST(k) as_float((k) & 0x7FFFFFF8)

// Traversal counters (bench/rays.py --count, kernels/geometry/trace_counts.cl): built
// with -DBVH_COUNT the walks add up what one ray does; without it BVH_COUNT_ADD is
// nothing and the walks' code is the same as if the counters did not exist.
typedef struct {
    int nodes;    // wide nodes tested (8 slab tests each)
    int entered;  // children entered (nodes and leaves), summed over those tests
    int leaves;   // leaves visited
    int packets;  // leaf packets tested (W primitives each)
} BvhCount;
#ifdef BVH_COUNT
#define BVH_COUNT_ADD(c, field, n) ((c)->field += (n))
#else
#define BVH_COUNT_ADD(c, field, n) ((void)0)
#endif

typedef struct {
    float3 o, d;
    float ix, iy, iz;     // 1 / d (components below 1e-20 in magnitude replaced by +-1e-20)
    int nx, ny, nz;       // row offsets of the near planes in a node (far = near ^ 8)
    float dsc;            // |d|_1, triangle tolerance scale
    float a, inva;        // d.d and 1 / d.d, spheres
    float time;           // the sample's time over the shutter, [0, 1): moving spheres (ellipsoid_intersector.cl)
} BvhRay;

inline float bvh_safe_inv(float x) {
    return 1.0f / (__builtin_fabsf(x) > 1.0e-20f ? x : (x < 0.0f ? -1.0e-20f : 1.0e-20f));
}

// The ray of o + t d given its divisions: ix, iy, iz = bvh_safe_inv(d.x, y, z), a = d.d,
// inva = 1 / a (0 where a = 0). A caller with a vector of rays (integrators/packet_trace.cl)
// divides for all of its lanes at once, the same floats as bvh_ray's.
inline BvhRay bvh_ray_of(float3 o, float3 d, float ix, float iy, float iz, float a, float inva) {
    BvhRay r;
    r.o = o;
    r.d = d;
    r.ix = ix;
    r.iy = iy;
    r.iz = iz;
    r.nx = r.ix >= 0.0f ? BVH_NODE_LO_X : BVH_NODE_HI_X;  // the near plane row; the far one is row ^ 8
    r.ny = r.iy >= 0.0f ? BVH_NODE_LO_Y : BVH_NODE_HI_Y;
    r.nz = r.iz >= 0.0f ? BVH_NODE_LO_Z : BVH_NODE_HI_Z;
    r.dsc = __builtin_fabsf(d.x) + __builtin_fabsf(d.y) + __builtin_fabsf(d.z);
    r.a = a;
    r.inva = inva;
    r.time = 0.0f;
    return r;
}

inline BvhRay bvh_ray(float3 o, float3 d) {
    const float a = d.x * d.x + d.y * d.y + d.z * d.z;
    return bvh_ray_of(o, d, bvh_safe_inv(d.x), bvh_safe_inv(d.y), bvh_safe_inv(d.z), a, a > 0.0f ? 1.0f / a : 0.0f);
}

// Slab test of the 8 children: entry distances in *tn, result: lanes entered before tcur.
// (plane - o) / d keeps the rounding relative to the distance.
#define BVH_ROW(nb, off) (*(__global const float8*)((nb) + (off)))
inline int8 bvh_node_test(__global const float* restrict nb, const BvhRay* r, float tcur, float8* tn) {
    const float8 tnx = (BVH_ROW(nb, r->nx) - r->o.x) * r->ix;
    const float8 tfx = (BVH_ROW(nb, r->nx ^ 8) - r->o.x) * r->ix;
    const float8 tny = (BVH_ROW(nb, r->ny) - r->o.y) * r->iy;
    const float8 tfy = (BVH_ROW(nb, r->ny ^ 8) - r->o.y) * r->iy;
    const float8 tnz = (BVH_ROW(nb, r->nz) - r->o.z) * r->iz;
    const float8 tfz = (BVH_ROW(nb, r->nz ^ 8) - r->o.z) * r->iz;
    const float8 n = GEOM_MAX(GEOM_MAX(tnx, tny), GEOM_MAX(tnz, (float8)(0.0f)));
    const float8 f = GEOM_MIN(GEOM_MIN(tfx, tfy), GEOM_MIN(tfz, (float8)(tcur)));
    *tn = n;
    const int8 ch = *(__global const int8*)(nb + BVH_CHILD_OFFSET);
    return (n <= f * BVH_BOX_EXPAND) & (ch != (int8)(BVH_EMPTY_REF));
}

// The lanes of a mask (all-ones / zero lanes) as bits. One vmovmskps where the target
// has AVX: the portable OR-reduction is ~8 instructions per node visit.
inline int bvh_bits(int8 m) {
#ifdef __AVX__
    return __builtin_ia32_movmskps256(as_float8(m));
#else
    const int8 b = m & (int8)(1, 2, 4, 8, 16, 32, 64, 128);
    const int4 c = b.lo | b.hi;
    const int2 e = c.lo | c.hi;
    return e.x | e.y;
#endif
}

#define bvh_lowest_lane(bits) __builtin_ctz(bits)

// The lanes of v below 0 as bits (the leaves among a node's child refs): vmovmskps reads
// the sign bits directly where the target has AVX.
inline int bvh_sign_bits(int8 v) {
#ifdef __AVX__
    return __builtin_ia32_movmskps256(as_float8(v));
#else
    return bvh_bits(v < (int8)(0));
#endif
}

// Lane `lane` of v. With AVX2 one vpermd: the portable way (the vector stored, one lane
// loaded back) costs a failed store-to-load forwarding (a 32-byte store read 4 bytes at
// a time) where the lane is needed at once.
inline int bvh_lane(int8 v, int lane) {
#ifdef __AVX2__
    return as_int8(__builtin_ia32_permvarsi256(v, (int8)(lane))).s0;
#else
    Int8Lanes u;
    u.v = v;
    return u.a[lane];
#endif
}

// v's lanes picked by idx & 7 (vpermd with AVX2).
inline int8 bvh_permute(int8 v, int8 idx) {
#ifdef __AVX2__
    return as_int8(__builtin_ia32_permvarsi256(v, idx));
#else
    Int8Lanes u, r;
    u.v = v;
    r.v = idx;
    for (int i = 0; i < 8; ++i) r.a[i] = u.a[r.a[i] & 7];
    return r.v;
#endif
}

// ascending sort of 8 keys: bitonic network, 6 compare-exchange stages
#define BVH_CX(k, SW, MASK)                                   \
    {                                                         \
        const int8 p = (k).SW;                                \
        const int8 lt = (k) < p;                              \
        const int8 lo = lt ? (k) : p, hi = lt ? p : (k);      \
        k = (int8)MASK ? lo : hi;                             \
    }
inline int8 bvh_sort8(int8 k) {
    BVH_CX(k, s10325476, (-1, 0, 0, -1, -1, 0, 0, -1))
    BVH_CX(k, s23016745, (-1, -1, 0, 0, 0, 0, -1, -1))
    BVH_CX(k, s10325476, (-1, 0, -1, 0, 0, -1, 0, -1))
    BVH_CX(k, s45670123, (-1, -1, -1, -1, 0, 0, 0, 0))
    BVH_CX(k, s23016745, (-1, -1, 0, 0, -1, -1, 0, 0))
    BVH_CX(k, s10325476, (-1, 0, -1, 0, -1, 0, -1, 0))
    return k;
}

// Prefetch what the entered children point to: the 4 lines of a node, the
// first 5 lines (one float8 packet) of a leaf.
#define BVH_PREFETCH_LINE(p) __builtin_prefetch((const void*)(ulong)(p))
inline void bvh_prefetch(__global const float* restrict nodes, __global const float* restrict prims,
                         __global const int* restrict chs, int bits) {
    for (; bits; bits &= bits - 1) {
        const int ref = chs[bvh_lowest_lane(bits)];
        __global const float* p = ref >= 0 ? nodes + (size_t)ref * BVH_NODE_FLOATS : LEAF_PRIMS(prims, ~ref);
        BVH_PREFETCH_LINE(p);
        BVH_PREFETCH_LINE(p + 16);
        BVH_PREFETCH_LINE(p + 32);
        BVH_PREFETCH_LINE(p + 48);
        if (ref < 0) BVH_PREFETCH_LINE(p + 64);
    }
}

// Any-hit test of a leaf's npk packets of one kind: whether one is hit with t < tmax
// (always inlined, so that both traversals get the same straight-line code).
inline __attribute__((always_inline)) bool bvh_leaf_any_hit(__global const float* restrict pk, int npk, int kind,
                                                            const BvhRay* R, float tmax, BvhCount* cnt) {
    if (kind == LEAF_TRI) {
        for (int i = 0; i < npk; ++i, pk += TRI_ROWS * GEOM_PACKET_W) {
            BVH_COUNT_ADD(cnt, packets, 1);
            if (tri_packet_any(pk, R->o, R->d, R->dsc, tmax)) return true;
        }
    } else if (kind == LEAF_PAR) {
        for (int i = 0; i < npk; ++i, pk += PAR_ROWS * GEOM_PACKET_W) {
            BVH_COUNT_ADD(cnt, packets, 1);
            if (par_packet_any(pk, R->o, R->d, R->dsc, tmax)) return true;
        }
    } else {
        for (int i = 0; i < npk; ++i, pk += SPH_ROWS * GEOM_PACKET_W) {
            BVH_COUNT_ADD(cnt, packets, 1);
            if (sph_packet_any(pk, R->o, R->d, R->a, R->inva, R->time, tmax)) return true;
        }
    }
    return false;
}

// A closest-hit walk through the tree, one node or leaf per step (bvh_walk_step), so
// that a caller can keep two walks in flight and interleave their steps: one walk's
// node and leaf loads (cache misses on large trees) then overlap the other's
// arithmetic (integrators/packet_trace.cl). bvh_trace runs one walk to its end.
typedef struct {
    BvhRay R;
    float tcur, hu, hv;  // the closest hit so far (tcur = tmax while none)
    int prim, found;
    int ref;             // the node or leaf of the next step
    int minkey;          // >= 0 when revisiting a node: only children with larger keys
    int sp;
    int st_ref[BVH_STACK];
    int st_key[BVH_STACK];
#ifdef BVH_COUNT
    BvhCount count;
#endif
} BvhWalk;

// Start a walk for the ray R (its time set), 0 < t < tmax; false if there is nothing to walk (no hit).
inline __attribute__((always_inline)) bool bvh_walk_begin_ray(BvhWalk* w, int root, const BvhRay* R, float tmax) {
    w->tcur = tmax;
    w->hu = w->hv = 0.0f;
    w->prim = 0;
    w->found = 0;
    w->ref = root;
    w->minkey = -1;
    w->sp = 0;
#ifdef BVH_COUNT
    w->count.nodes = w->count.entered = w->count.leaves = w->count.packets = 0;
#endif
    if (root == BVH_EMPTY_REF || !(tmax > 0.0f)) return false;
    w->R = *R;
    return w->R.a > 0.0f;
}

// Start a walk for o + t d, 0 < t < tmax; false if there is nothing to walk (no hit).
inline __attribute__((always_inline)) bool bvh_walk_begin(BvhWalk* w, int root, float3 o, float3 d, float tmax,
                                                          float time) {
    BvhRay R = bvh_ray(o, d);
    R.time = time;
    return bvh_walk_begin_ray(w, root, &R, tmax);
}

// One step of the ordered traversal: test the node w->ref (descending into its nearest
// entered child, pushing the others) or the leaf w->ref, then pop if needed. Returns
// false when the walk is over (w->found, w->tcur, hu, hv, prim: its closest hit).
inline __attribute__((always_inline)) bool bvh_walk_step(__global const float* restrict nodes,
                                                         __global const float* restrict prims, BvhWalk* w) {
    bool pop = true;
    const int ref = w->ref;
    if (ref >= 0) {
        __global const float* restrict nb = nodes + (size_t)ref * BVH_NODE_FLOATS;
        float8 tn;
        int8 m = bvh_node_test(nb, &w->R, w->tcur, &tn);
        const int8 key = (as_int8(tn) & (int8)(0x7FFFFFF8)) | BVH_LANES;
        if (w->minkey >= 0) {
            m &= key > (int8)(w->minkey);
            w->minkey = -1;
        }
        const int bits = bvh_bits(m);
        BVH_COUNT_ADD(&w->count, nodes, 1);
        BVH_COUNT_ADD(&w->count, entered, __builtin_popcount(bits));
        if (bits) {
            pop = false;
            // the child refs straight from the node (its line is in L1 after the slab test)
            __global const int* restrict chs = (__global const int*)(nb + BVH_CHILD_OFFSET);
            int sp = w->sp;
            if ((bits & (bits - 1)) == 0) {
                w->ref = chs[bvh_lowest_lane(bits)];
            } else {
                bvh_prefetch(nodes, prims, chs, bits);
                const int h = __builtin_popcount(bits);
                if (h == 2) {
                    int kn = bvh_lane(key, bvh_lowest_lane(bits)), kf = bvh_lane(key, bvh_lowest_lane(bits & (bits - 1)));
                    if (kf < kn) {
                        const int tmp = kn;
                        kn = kf;
                        kf = tmp;
                    }
                    if (sp < BVH_PUSH_LIMIT) {
                        w->st_ref[sp] = chs[kf & 7];
                        w->st_key[sp] = kf;
                    } else {
                        w->st_ref[sp] = ref | BVH_REVISIT;
                        w->st_key[sp] = kn;
                    }
                    ++sp;
                    w->ref = chs[kn & 7];
                } else {
                    const int8 ks = bvh_sort8(m ? key : (int8)(BVH_KEY_MISS));
                    const int k0 = ks.s0;
                    if (sp + h - 1 <= BVH_PUSH_LIMIT) {
                        // keys h-1 .. 1 (farthest first) and their refs at sp .. sp + h - 2, two
                        // vector stores; the lanes above sp + h - 2 get garbage, above the stack's top
                        // (h >= 3 here, so sp + 8 <= BVH_PUSH_LIMIT + 6 < BVH_STACK)
                        const int8 rk = bvh_permute(ks, (int8)(h - 1) - BVH_LANES);
                        const int8 cv = *(__global const int8*)(nb + BVH_CHILD_OFFSET);
                        const int8 rr = bvh_permute(cv, rk);
                        __builtin_memcpy(w->st_key + sp, &rk, sizeof rk);  // (unaligned stores)
                        __builtin_memcpy(w->st_ref + sp, &rr, sizeof rr);
                        sp += h - 1;
                    } else {
                        w->st_ref[sp] = ref | BVH_REVISIT;
                        w->st_key[sp] = k0;
                        ++sp;
                    }
                    w->ref = chs[k0 & 7];
                }
                w->sp = sp;
            }
        }
    } else {
        const int code = ~ref;
        const int npk = LEAF_PACKETS(code);
        const int kind = LEAF_KIND(code);
        __global const float* restrict pk = LEAF_PRIMS(prims, code);
        BVH_COUNT_ADD(&w->count, leaves, 1);
        BVH_COUNT_ADD(&w->count, packets, npk);
        if (kind == LEAF_TRI) {
            for (int i = 0; i < npk; ++i, pk += TRI_ROWS * GEOM_PACKET_W)
                w->found |= tri_packet_closest(pk, w->R.o, w->R.d, w->R.dsc, &w->tcur, &w->hu, &w->hv, &w->prim);
        } else if (kind == LEAF_PAR) {
            ParLeafHit h;
            if (npk == 1 && par_packet_single(pk)) {
                // a wall (one parallelogram in all lanes): the scalar test, called from here (+4-6 %
                // on camera rays over going through par_leaf_closest)
                h.t = w->tcur;
                h.found = 0;
                par_single_closest(pk, w->R.o, w->R.d, w->R.dsc, &h);
            } else {
                h = par_leaf_closest(pk, npk, w->R.o, w->R.d, w->R.dsc, w->tcur);
            }
            if (h.found) {
                w->found = 1;
                w->tcur = h.t;
                w->hu = h.u;
                w->hv = h.v;
                w->prim = h.prim;
            }
        } else {
            for (int i = 0; i < npk; ++i, pk += SPH_ROWS * GEOM_PACKET_W)
                w->found |= sph_packet_closest(pk, w->R.o, w->R.d, w->R.a, w->R.inva, w->R.time, &w->tcur, &w->prim,
                                               &w->hu, &w->hv);
        }
    }
    if (!pop) return true;
    const float limit = w->tcur * BVH_BOX_EXPAND;
    int sp = w->sp;
    while (sp > 0) {
        --sp;
        const int k = w->st_key[sp];
        if (BVH_KEY_DIST(k) <= limit) {
            int r = w->st_ref[sp];
            if (r >= 0 && (r & BVH_REVISIT)) {
                r ^= BVH_REVISIT;
                w->minkey = k;
            }
            w->ref = r;
            w->sp = sp;
            return true;
        }
    }
    w->sp = 0;
    return false;
}

// Closest hit with 0 < t < tmax: on a hit fills *hit and returns true, on a miss *hit is untouched.
inline bool bvh_trace(__global const float* restrict nodes, __global const float* restrict prims, int root,
                      float3 o, float3 d, float tmax, float time, Hit* hit) {
    BvhWalk w;
    if (!bvh_walk_begin(&w, root, o, d, tmax, time)) return false;
    while (bvh_walk_step(nodes, prims, &w)) {
    }
    if (w.found) {
        hit->t = w.tcur;
        hit->u = w.hu;
        hit->v = w.hv;
        hit->prim = w.prim;
    }
    return w.found;
}

inline bool bvh_closest(__global const float* restrict nodes, __global const float* restrict prims, int root,
                        float3 o, float3 d, float tmax, Hit* hit) {
    return bvh_trace(nodes, prims, root, o, d, tmax, 0.0f, hit);
}

// bvh_closest at a time over the shutter (moving spheres: geometry/ellipsoid_intersector.cl).
inline bool bvh_closest_at(__global const float* restrict nodes, __global const float* restrict prims, int root,
                           float3 o, float3 d, float tmax, float time, Hit* hit) {
    return bvh_trace(nodes, prims, root, o, d, tmax, time, hit);
}

// Any hit with 0 < t < tmax of the ray R (its time set; shadow rays): a node's entered
// leaves before its inner nodes.
// cnt: where -DBVH_COUNT builds add up the walk's work (unused otherwise).
inline __attribute__((always_inline)) bool bvh_occluded_ray(__global const float* restrict nodes,
                                                            __global const float* restrict prims, int root,
                                                            const BvhRay* Rp, float tmax, BvhCount* cnt) {
    if (root == BVH_EMPTY_REF || !(tmax > 0.0f) || !(Rp->a > 0.0f)) return false;
    const BvhRay R = *Rp;
    int st_ref[BVH_STACK];
    int st_key[BVH_STACK];
    int sp = 0;
    int ref = root;
    int minlane = -1;  // >= 0 when revisiting a node: only the slots after it
    for (;;) {
        if (ref >= 0) {
            __global const float* restrict nb = nodes + (size_t)ref * BVH_NODE_FLOATS;
            float8 tn;
            int8 m = bvh_node_test(nb, &R, tmax, &tn);
            if (minlane >= 0) {
                m &= BVH_LANES > (int8)(minlane);
                minlane = -1;
            }
            int bits = bvh_bits(m);
            BVH_COUNT_ADD(cnt, nodes, 1);
            BVH_COUNT_ADD(cnt, entered, __builtin_popcount(bits));
            if (bits) {
                __global const int* restrict chs = (__global const int*)(nb + BVH_CHILD_OFFSET);
                int first = bvh_lowest_lane(bits);
                if (bits & (bits - 1)) {
                    bvh_prefetch(nodes, prims, chs, bits);
                    if (sp + __builtin_popcount(bits) - 1 <= BVH_PUSH_LIMIT) {
                        // Leaves before inner nodes: a leaf may end the walk at once, a node only
                        // leads to more boxes. The first entered leaf is taken now, the other
                        // leaves pushed last (popped first), the nodes under them.
                        const int lv = bits & bvh_sign_bits(*(__global const int8*)(nb + BVH_CHILD_OFFSET));
                        first = bvh_lowest_lane(lv ? lv : bits);
                        for (int nv = bits & ~lv & ~(1 << first); nv; nv &= nv - 1) st_ref[sp++] = chs[bvh_lowest_lane(nv)];
                        for (int lr = lv & ~(1 << first); lr; lr &= lr - 1) st_ref[sp++] = chs[bvh_lowest_lane(lr)];
                    } else {
                        st_ref[sp] = ref | BVH_REVISIT;
                        st_key[sp] = first;
                        ++sp;
                    }
                }
                ref = chs[first];
                continue;
            }
        } else {
            const int code = ~ref;
            const int npk = LEAF_PACKETS(code);
            const int kind = LEAF_KIND(code);
            __global const float* restrict pk = LEAF_PRIMS(prims, code);
            BVH_COUNT_ADD(cnt, leaves, 1);
            if (bvh_leaf_any_hit(pk, npk, kind, &R, tmax, cnt)) return true;
        }
        if (sp == 0) return false;
        ref = st_ref[--sp];
        if (ref >= 0 && (ref & BVH_REVISIT)) {
            ref ^= BVH_REVISIT;
            minlane = st_key[sp];
        }
    }
}

// bvh_occluded_ray for o + t d at a time over the shutter.
inline __attribute__((always_inline)) bool bvh_occluded_walk(__global const float* restrict nodes,
                                                             __global const float* restrict prims, int root, float3 o,
                                                             float3 d, float tmax, float time, BvhCount* cnt) {
    if (root == BVH_EMPTY_REF || !(tmax > 0.0f)) return false;
    BvhRay R = bvh_ray(o, d);
    R.time = time;
    return bvh_occluded_ray(nodes, prims, root, &R, tmax, cnt);
}

inline bool bvh_occluded_at(__global const float* restrict nodes, __global const float* restrict prims, int root,
                            float3 o, float3 d, float tmax, float time) {
    BvhCount unused;
    return bvh_occluded_walk(nodes, prims, root, o, d, tmax, time, &unused);
}

// Any hit with 0 < t < tmax (shadow rays), at time 0.
inline bool bvh_occluded(__global const float* restrict nodes, __global const float* restrict prims, int root,
                         float3 o, float3 d, float tmax) {
    return bvh_occluded_at(nodes, prims, root, o, d, tmax, 0.0f);
}

#endif
