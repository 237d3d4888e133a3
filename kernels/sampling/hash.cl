// Counter-based random numbers: a stateless hash of (job seed, pixel, sample, dimension).
//
// Nothing is carried from one sample to the next, so sample i of pixel (x, y)
// draws the same numbers whatever the tile size, the worker or the retry.
// mix32 (Wellons' lowbias32: two multiply-xorshift rounds, full avalanche) is what
// the sampler (sampling/sobol_owen.cl) builds its keys from; pcg4d is the 4-D
// PCG-style hash of Jarzynski & Olano (JCGT 2020), 12 multiplies for 4 outputs.
// Lane-generic (core/lanes.cl): the same text hashes one sample or a packet.
#ifndef SAMPLING_HASH_CL
#define SAMPLING_HASH_CL

#include "core/lanes.cl"

inline lu4 pcg4d(lu4 v) {
    v.x = v.x * 1664525u + 1013904223u;
    v.y = v.y * 1664525u + 1013904223u;
    v.z = v.z * 1664525u + 1013904223u;
    v.w = v.w * 1664525u + 1013904223u;
    v.x += v.y * v.w; v.y += v.z * v.x; v.z += v.x * v.y; v.w += v.y * v.z;
    v.x ^= v.x >> 16u; v.y ^= v.y >> 16u; v.z ^= v.z >> 16u; v.w ^= v.w >> 16u;
    v.x += v.y * v.w; v.y += v.z * v.x; v.z += v.x * v.y; v.w += v.y * v.z;
    return v;
}

inline lu hash4(lu a, lu b, lu c, lu d) { return pcg4d(u4(a, b, c, d)).x; }

// A 32-bit integer hash with full avalanche (lowbias32), on lanes and on one uint.
inline lu mix32(lu x) {
    x ^= x >> 16;
    x *= 0x21f0aaadu;
    x ^= x >> 15;
    x *= 0x735a2d97u;
    x ^= x >> 15;
    return x;
}
inline uint mix32u(uint x) {
    x ^= x >> 16;
    x *= 0x21f0aaadu;
    x ^= x >> 15;
    x *= 0x735a2d97u;
    x ^= x >> 15;
    return x;
}


// [0, 1) from the top 24 bits: exactly representable, never 1.0f.
inline lf uint_to_unit_float(lu x) { return li_to_lf(lu_as_li(x >> 8)) * (1.0f / 16777216.0f); }

#endif
