// A density grid in a plain buffer, sampled trilinearly with clamp-to-edge.
//
// data[(z * ny + y) * nx + x] is the sample at the centre of voxel (x, y, z)
// (numpy's g[z, y, x], x fastest). Positions are voxel-centre coordinates:
// voxel i's centre is at i, the grid's box is [-0.5, n - 0.5] on each axis.
// Between centres the value is trilinear; beyond the outermost centres the
// coordinate is clamped, which repeats the edge value (clamp-to-edge).
#ifndef VOLUMES_GRID_TRILINEAR_CL
#define VOLUMES_GRID_TRILINEAR_CL

#include "core/math.cl"

typedef struct {
    __global const float* data;
    int nx, ny, nz;
    float3 hi;      // (nx - 1, ny - 1, nz - 1): the clamp limits
} VolumeGrid;

inline VolumeGrid grid_make(__global const float* data, int4 dims) {
    VolumeGrid g;
    g.data = data;
    g.nx = dims.x; g.ny = dims.y; g.nz = dims.z;
    g.hi = (float3)((float)(dims.x - 1), (float)(dims.y - 1), (float)(dims.z - 1));
    return g;
}

inline float lerpf(float a, float b, float t) { return a + t * (b - a); }

inline float grid_trilinear(const VolumeGrid* g, float3 p) {
    p = fmin(fmax(p, 0.0f), g->hi);
    // p >= 0: truncation is floor (PoCL's floor() is a call).
    int x0 = (int)p.x, y0 = (int)p.y, z0 = (int)p.z;
    float tx = p.x - (float)x0, ty = p.y - (float)y0, tz = p.z - (float)z0;
    int dx = x0 + 1 < g->nx ? 1 : 0;
    int dy = y0 + 1 < g->ny ? g->nx : 0;
    int dz = z0 + 1 < g->nz ? g->nx * g->ny : 0;
    __global const float* c = g->data + (z0 * g->ny + y0) * g->nx + x0;
    float c00 = lerpf(c[0], c[dx], tx);
    float c10 = lerpf(c[dy], c[dy + dx], tx);
    float c01 = lerpf(c[dz], c[dz + dx], tx);
    float c11 = lerpf(c[dz + dy], c[dz + dy + dx], tx);
    return lerpf(lerpf(c00, c10, ty), lerpf(c01, c11, ty), tz);
}

// Central differences of the trilinear field, one voxel either side, in voxel units.
inline float3 grid_gradient(const VolumeGrid* g, float3 p) {
    float3 ex = (float3)(1.0f, 0.0f, 0.0f), ey = (float3)(0.0f, 1.0f, 0.0f), ez = (float3)(0.0f, 0.0f, 1.0f);
    return 0.5f * (float3)(grid_trilinear(g, p + ex) - grid_trilinear(g, p - ex),
                           grid_trilinear(g, p + ey) - grid_trilinear(g, p - ey),
                           grid_trilinear(g, p + ez) - grid_trilinear(g, p - ez));
}

// Empty-space skipping. The grid's cells are grouped in blocks of 4^3 (a sample
// at p belongs to block floor(clamp(p)) >> 2); occ[(bz * bny + by) * bnx + bx]
// is 0 only where no sample in the block can have opacity > 0 (the host checks
// the block's density range, its trilinear footprint included, against the
// transfer table), so skipping such samples changes nothing.
#define VOLUME_BLOCK_SHIFT 2
#define VOLUME_BLOCK 4

typedef struct {
    __global const uchar* occ;
    int bnx, bny, bnz;
} Occupancy;

// The block of position p (voxel-centre coordinates) and whether it may be visible.
inline int block_occupied(const VolumeGrid* g, const Occupancy* o, float3 p, int3* b) {
    float3 pc = fmin(fmax(p, 0.0f), g->hi);
    *b = (int3)((int)pc.x >> VOLUME_BLOCK_SHIFT, (int)pc.y >> VOLUME_BLOCK_SHIFT, (int)pc.z >> VOLUME_BLOCK_SHIFT);
    return o->occ[(b->z * o->bny + b->y) * o->bnx + b->x] != 0;
}

// Where the ray o + t d (inv_d = 1 / d) leaves block b; the grid's outermost blocks
// reach to the grid's box, and beyond it where p is clamped.
inline float block_exit(const Occupancy* o, int3 b, float3 o3, float3 inv_d) {
    const float far = 3.0e38f;
    float3 lo = (float3)((float)(b.x << VOLUME_BLOCK_SHIFT), (float)(b.y << VOLUME_BLOCK_SHIFT),
                         (float)(b.z << VOLUME_BLOCK_SHIFT));
    float3 hi = lo + (float)VOLUME_BLOCK;
    float tx = inv_d.x > 0.0f ? (b.x + 1 < o->bnx ? (hi.x - o3.x) * inv_d.x : far) : (b.x > 0 ? (lo.x - o3.x) * inv_d.x : far);
    float ty = inv_d.y > 0.0f ? (b.y + 1 < o->bny ? (hi.y - o3.y) * inv_d.y : far) : (b.y > 0 ? (lo.y - o3.y) * inv_d.y : far);
    float tz = inv_d.z > 0.0f ? (b.z + 1 < o->bnz ? (hi.z - o3.z) * inv_d.z : far) : (b.z > 0 ? (lo.z - o3.z) * inv_d.z : far);
    return fmin(tx, fmin(ty, tz));
}

// Parametric entry and exit of the ray o + t d with the box [lo, hi] (slab test).
// Returns whether the ray's line meets the box; *t0 <= *t1 then.
inline int box_span(float3 o, float3 d, float3 lo, float3 hi, float* t0, float* t1) {
    const float tiny = 1.0e-30f;
    float3 inv = (float3)(1.0f / (fabs(d.x) > tiny ? d.x : tiny),
                          1.0f / (fabs(d.y) > tiny ? d.y : tiny),
                          1.0f / (fabs(d.z) > tiny ? d.z : tiny));
    float3 ta = (lo - o) * inv, tb = (hi - o) * inv;
    float3 tn = fmin(ta, tb), tf = fmax(ta, tb);
    *t0 = fmax(tn.x, fmax(tn.y, tn.z));
    *t1 = fmin(tf.x, fmin(tf.y, tf.z));
    return *t0 <= *t1;
}

#endif
