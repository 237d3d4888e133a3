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


def one_time_note(shutter_open: bool, passes: int) -> str | None:
    """Why a photon render under an open shutter will not look blurred, or None: with one pass it is the still
    at that pass's one time (correct in expectation over seeds, not a blur); the blur is the mean of many
    passes (docs/animation.md, Photon mapping under an open shutter). Logged by each renderer of the scene, not
    refused: a 1-pass preview of a blurred shot is a fair thing to ask for."""
    if not shutter_open or passes != 1:
        return None
    return (
        "integrator.passes is 1 under an open camera.shutter: photon mapping gives each pass one time over the "
        "shutter, so this image is a still at one time, not a motion blur; a blurred photon image wants many passes"
    )
