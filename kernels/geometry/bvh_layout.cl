// Device layout of the BVH and its leaf packets (declared in kernels/layout/bvh.py,
// which worker/bvh/_build.c builds against), and the small vector helpers of the
// intersection core.
// float32 throughout.
//
// The layout itself (nodes, child references and leaf codes, the primitive packets'
// rows) is declared in kernels/layout/bvh.py; its #defines and the BvhNode struct
// come first in every program (kernels.layout.opencl_prelude).
//
// PERFORMANCE RULE (PoCL 3.0 from PyPI): OpenCL builtin functions (vload8,
// select, min, max, fabs, any, dot, sqrt, ...) are NOT inlined there: each is
// a call through the PLT into PoCL's kernel library, which made the first
// version of this traversal 1.4-1.7x slower. Hot code below uses only
// operators, swizzles, as_typeN() and clang __builtin_* (all inline; Debian's
// PoCL 3.1 inlines the builtins too, so this costs nothing there).
#ifndef GEOMETRY_BVH_LAYOUT_CL
#define GEOMETRY_BVH_LAYOUT_CL

#ifndef GEOM_PACKET_W
#define GEOM_PACKET_W 8
#endif

#define GEOM_CAT_(a, b) a##b
#define GEOM_CAT(a, b) GEOM_CAT_(a, b)
#define PKF GEOM_CAT(float, GEOM_PACKET_W)
#define PKI GEOM_CAT(int, GEOM_PACKET_W)
#define PK_AS_F GEOM_CAT(as_float, GEOM_PACKET_W)
#define PK_AS_I GEOM_CAT(as_int, GEOM_PACKET_W)
// rows are GEOM_PACKET_W-float aligned (buffers are allocated 128-byte aligned)
#define PK_LOAD(pk, row) (*(__global const PKF*)((pk) + (row) * GEOM_PACKET_W))

// BVH_*, TRI_/PAR_/SPH_ rows, LEAF_* kinds and shifts: kernels/layout/bvh.py.
#define LEAF_KIND(code) ((code) >> LEAF_KIND_SHIFT)
#define LEAF_PACKETS(code) ((((code) >> LEAF_PACKETS_SHIFT) & (LEAF_MAX_PACKETS - 1)) + 1)
#define LEAF_OFFSET(code) ((code) & ((1 << LEAF_OFFSET_BITS) - 1))
// the first packet of a leaf
#define LEAF_PRIMS(prims, code) ((prims) + (size_t)LEAF_OFFSET(code) * (2 * GEOM_PACKET_W))

// Branch-free helpers on the packet and node vector types (no builtin calls).
#define GEOM_MIN(a, b) ((a) < (b) ? (a) : (b))
#define GEOM_MAX(a, b) ((a) > (b) ? (a) : (b))

inline PKF pk_abs(PKF x) { return PK_AS_F(PK_AS_I(x) & (PKI)(0x7FFFFFFF)); }

// Whether any lane of m has its sign bit set (one vmovmskps with AVX).
inline bool pk_any(PKI m) {
#if GEOM_PACKET_W == 8 && defined(__AVX__)
    return __builtin_ia32_movmskps256(as_float8(m)) != 0;
#elif GEOM_PACKET_W == 4 && defined(__AVX__)
    return __builtin_ia32_movmskps(as_float4(m)) != 0;
#else
#if GEOM_PACKET_W == 8
    const int4 a = m.lo | m.hi;
#else
    const int4 a = m;
#endif
    const int2 b = a.lo | a.hi;
    return (b.x | b.y) < 0;
#endif
}

// The lowest lane of m set (m has at least one lane set).
inline int pk_lowest_lane(PKI m) {
#if GEOM_PACKET_W == 8 && defined(__AVX__)
    return __builtin_ctz(__builtin_ia32_movmskps256(as_float8(m)));
#elif GEOM_PACKET_W == 4 && defined(__AVX__)
    return __builtin_ctz(__builtin_ia32_movmskps(as_float4(m)));
#else
    union { PKI v; int a[GEOM_PACKET_W]; } u;
    u.v = m;
    int l = 0;
    for (int i = GEOM_PACKET_W - 1; i >= 0; --i)
        if (u.a[i]) l = i;
    return l;
#endif
}

inline float pk_hmin(PKF v) {
#if GEOM_PACKET_W == 8
    const float4 a = GEOM_MIN(v.lo, v.hi);
#else
    const float4 a = v;
#endif
    const float2 b = GEOM_MIN(a.lo, a.hi);
    return GEOM_MIN(b.x, b.y);
}

typedef union { PKF v; float a[GEOM_PACKET_W]; } PkLanes;
typedef union { int8 v; int a[8]; } Int8Lanes;

// The lanes of m set (sign bits), as bits: one vmovmskps with AVX.
inline int pk_bits(PKI m) {
#if GEOM_PACKET_W == 8 && defined(__AVX__)
    return __builtin_ia32_movmskps256(as_float8(m));
#elif GEOM_PACKET_W == 4 && defined(__AVX__)
    return __builtin_ia32_movmskps(as_float4(m));
#else
    union { PKI v; int a[GEOM_PACKET_W]; } u;
    u.v = m;
    int b = 0;
    for (int i = 0; i < GEOM_PACKET_W; ++i) b |= (u.a[i] < 0) << i;
    return b;
#endif
}

// Lane `lane` of v. With AVX2 one vpermps: the union's way (the vector stored, one lane
// loaded back at a computed address) waits for a failed store-to-load forwarding where
// the lane is needed at once, as at the end of a leaf test.
inline float pk_lane(PKF v, int lane) {
#if GEOM_PACKET_W == 8 && defined(__AVX2__)
    return as_float8(__builtin_ia32_permvarsf256(v, (int8)(lane))).s0;
#else
    PkLanes u;
    u.v = v;
    return u.a[lane];
#endif
}

#endif
