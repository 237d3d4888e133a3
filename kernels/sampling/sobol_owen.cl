// Padded, Owen-scrambled Sobol' points (Burley, "Practical Hash-based Owen
// Scrambling", JCGT 2020).
//
// Each 1-D or 2-D request of a path gets its own dimension number `dim`.
// For that request the sample index is shuffled by a nested-uniform scramble
// seeded with hash(seed, pixel, dim), the first two Sobol' dimensions are taken
// at the shuffled index and each is Owen-scrambled with its own seed. Every
// 2-D request is then a well-stratified (0, 2)-sequence on its own, and
// different requests are decorrelated. The sampler is fully determined by
// (job seed, pixel, sample index, dim): nothing depends on the tile.
#ifndef SAMPLING_SOBOL_OWEN_CL
#define SAMPLING_SOBOL_OWEN_CL

#include "sampling/hash.cl"

inline uint reverse_bits32(uint x) {
    x = ((x >> 1) & 0x55555555u) | ((x & 0x55555555u) << 1);
    x = ((x >> 2) & 0x33333333u) | ((x & 0x33333333u) << 2);
    x = ((x >> 4) & 0x0F0F0F0Fu) | ((x & 0x0F0F0F0Fu) << 4);
    x = ((x >> 8) & 0x00FF00FFu) | ((x & 0x00FF00FFu) << 8);
    return (x >> 16) | (x << 16);
}

// Laine-Karras style permutation: bit k of the output depends only on bits <= k.
inline uint laine_karras_permutation(uint x, uint seed) {
    x += seed;
    x ^= x * 0x6c50b47cu;
    x ^= x * 0xb82f1e52u;
    x ^= x * 0xc7afe638u;
    x ^= x * 0x8d22f6e6u;
    return x;
}

// Owen scrambling of a 32-bit fixed-point coordinate (bits reversed so that the
// permutation's "lower bits first" becomes "high bits first").
inline uint nested_uniform_scramble(uint x, uint seed) {
    return reverse_bits32(laine_karras_permutation(reverse_bits32(x), seed));
}

// Sobol' dimension 0 is the van der Corput sequence; dimension 1 uses the
// Pascal-matrix generator (direction numbers v_{k+1} = v_k ^ (v_k >> 1)).
inline uint sobol_dim0(uint i) { return reverse_bits32(i); }

inline uint sobol_dim1(uint i) {
    uint r = 0u;
    for (uint v = 1u << 31; i != 0u; i >>= 1, v ^= v >> 1)
        if (i & 1u) r ^= v;
    return r;
}

typedef struct {
    uint seed;    // job seed
    uint pixel;   // y * film width + x (film coordinates, never tile-relative)
    uint index;   // sample index within the pixel
    uint dim;     // next dimension to hand out
    uint kind;    // 0: Owen-scrambled Sobol', 1: independent (hash only)
} Sampler;

inline Sampler sampler_start(uint seed, uint pixel, uint index, uint kind) {
    Sampler s; s.seed = seed; s.pixel = pixel; s.index = index; s.dim = 0u; s.kind = kind;
    return s;
}

inline float sampler_independent(const Sampler* s, uint dim) {
    return uint_to_unit_float(hash4(s->seed, s->pixel, s->index, dim));
}

inline float2 sobol_owen_2d(uint index, uint seed) {
    uint i = nested_uniform_scramble(index, seed);
    uint x = nested_uniform_scramble(sobol_dim0(i), seed ^ 0x9e3779b9u);
    uint y = nested_uniform_scramble(sobol_dim1(i), seed ^ 0x85ebca6bu);
    return (float2)(uint_to_unit_float(x), uint_to_unit_float(y));
}

inline float sampler_next_1d(Sampler* s) {
    uint dim = s->dim++;
    if (s->kind != 0u) return sampler_independent(s, dim);
    uint seed = hash4(s->seed, s->pixel, dim, 0x51ed270bu);
    uint i = nested_uniform_scramble(s->index, seed);
    return uint_to_unit_float(nested_uniform_scramble(sobol_dim0(i), seed ^ 0x9e3779b9u));
}

inline float2 sampler_next_2d(Sampler* s) {
    uint dim = s->dim;
    s->dim += 2u;
    if (s->kind != 0u) return (float2)(sampler_independent(s, dim), sampler_independent(s, dim + 1u));
    return sobol_owen_2d(s->index, hash4(s->seed, s->pixel, dim, 0x2c1b3c6du));
}

#endif
