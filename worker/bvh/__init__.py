"""Host-side BVH: a compiled binned-SAH builder, collapsed to an 8-wide BVH for the device."""

from .build import BVH, build_bvh

__all__ = ["BVH", "build_bvh"]
