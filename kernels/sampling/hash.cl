// Counter-based random numbers: a stateless hash of (job seed, pixel, sample, dimension).
//
// Nothing is carried from one sample to the next, so sample i of pixel (x, y)
// draws the same numbers whatever the tile size, the worker or the retry.
// pcg4d is the 4-D PCG-style hash of Jarzynski & Olano (JCGT 2020): every output
// bit depends on every input bit after its three multiply-xorshift rounds.
#ifndef SAMPLING_HASH_CL
#define SAMPLING_HASH_CL

inline uint4 pcg4d(uint4 v) {
    v = v * 1664525u + 1013904223u;
    v.x += v.y * v.w; v.y += v.z * v.x; v.z += v.x * v.y; v.w += v.y * v.z;
    v ^= v >> 16u;
    v.x += v.y * v.w; v.y += v.z * v.x; v.z += v.x * v.y; v.w += v.y * v.z;
    return v;
}

inline uint hash4(uint a, uint b, uint c, uint d) { return pcg4d((uint4)(a, b, c, d)).x; }

// [0, 1) from the top 24 bits: exactly representable, never 1.0f.
inline float uint_to_unit_float(uint x) { return (float)(x >> 8) * (1.0f / 16777216.0f); }

#endif
