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

from service.scene.camera import FOV_AXES, tan_half_fov_y

__all__ = ["FOV_AXES", "tan_half_fov_y"]
