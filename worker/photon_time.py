"""The time over the shutter of a photon-mapping pass.

Photon mapping under an open shutter gives each pass ONE time (kernels/integrators/photon_trace.cl
and photon_gather.cl): its photons are traced and its camera rays gathered at it, so a pass is
an exact still at that time and the image, the mean of the passes, converges to the blur as
passes are added. The times are stratified over the shutter: pass p of P has its time in
[p / P, (p + 1) / P), jittered by a hash of (seed, p), so every worker (a farm photon task, a
gather tile, an in-process render) computes the same time for the same pass.
"""

from __future__ import annotations

MASK64 = (1 << 64) - 1


def splitmix64(x: int) -> int:
    """The splitmix64 finaliser: a well-mixed 64-bit integer of ``x``."""
    x = (x + 0x9E3779B97F4A7C15) & MASK64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & MASK64
    return x ^ (x >> 31)


def pass_time(seed: int, pass_index: int, passes: int) -> float:
    """Pass ``pass_index``'s time over the shutter (0..1) of ``passes`` passes under ``seed``."""
    jitter = (splitmix64((seed << 32) ^ pass_index) >> 40) / float(1 << 24)
    return (pass_index % passes + jitter) / passes
