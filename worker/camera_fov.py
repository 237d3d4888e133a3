"""The field of view along a chosen film axis, as the vertical tan(fov/2) the camera kernels take.

A camera's ``fov`` may be measured along the film's width (``x``), its height
(``y``), its diagonal, or the smaller / larger of width and height (Mitsuba 3's
``fov_axis``: x, y, diagonal, smaller, larger). The pinhole and thin-lens
kernels scale their up vector by tan(fov_y / 2) and right by aspect × that
(kernels/camera/pinhole.cl), so every axis converts to tan(fov_y / 2), with
aspect = width / height:

    y:         tan(fov/2)
    x:         tan(fov/2) / aspect
    diagonal:  tan(fov/2) / sqrt(1 + aspect²)      (the half-diagonal is tan_y sqrt(aspect² + 1))
    smaller:   x if aspect < 1 else y
    larger:    x if aspect > 1 else y
"""

from __future__ import annotations

import math

FOV_AXES = ("x", "y", "diagonal", "smaller", "larger")


def tan_half_fov_y(fov_deg: float, axis: str, aspect: float) -> float:
    """tan(fov_y / 2) for a field of view of fov_deg degrees along `axis` of a film of aspect width / height."""
    if not 0.0 < fov_deg < 180.0:
        raise ValueError(f"fov: must be in (0, 180) degrees, got {fov_deg}")
    if not aspect > 0.0:
        raise ValueError(f"aspect: must be > 0, got {aspect}")
    t = math.tan(math.radians(fov_deg) / 2.0)
    if axis == "smaller":
        axis = "x" if aspect < 1.0 else "y"
    elif axis == "larger":
        axis = "x" if aspect > 1.0 else "y"
    if axis == "y":
        return t
    if axis == "x":
        return t / aspect
    if axis == "diagonal":
        return t / math.sqrt(1.0 + aspect * aspect)
    raise ValueError(f"fov_axis: must be one of {', '.join(FOV_AXES)}, got {axis!r}")
