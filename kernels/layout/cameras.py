"""The camera type codes (kernels/camera/camera.cl: camera_primary; worker/scene_compile.py: camera_vectors)."""

from __future__ import annotations

from .records import Constants

TYPES = Constants({"CAMERA_PERSPECTIVE": 0, "CAMERA_THIN_LENS": 1, "CAMERA_ORTHOGRAPHIC": 2}, "camera types")

FAMILY = (TYPES,)
