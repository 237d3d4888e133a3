"""Compiled helpers of clfarm (everything else is configured in pyproject.toml)."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "worker.bvh._build",
            sources=["worker/bvh/_build.c"],
            # generated from kernels/layout/bvh.py (python -m kernels.layout), committed
            depends=["worker/bvh/bvh_layout.h", "worker/bvh/bvh_lanes.h"],  # bvh_lanes.h: shared with _refit.c
            extra_compile_args=["-O3", "-std=c99", "-fno-math-errno", "-pthread"],
            extra_link_args=["-pthread"],  # the builder's threads (worker/bvh/_build.c)
        ),
        # the BVH refit of a sequence's moved frames (worker/bvh/refit.py), against the same layout header
        Extension(
            "worker.bvh._refit",
            sources=["worker/bvh/_refit.c"],
            depends=["worker/bvh/bvh_layout.h", "worker/bvh/bvh_lanes.h"],
            extra_compile_args=["-O3", "-std=c99", "-fno-math-errno"],
        ),
        # the triangles' geometric normals (worker/scene_compile.py falls back to numpy without it);
        # no fused multiply-adds: the same roundings as numpy's, so the same bits
        Extension(
            "worker._triangle_normals",
            sources=["worker/_triangle_normals.c"],
            extra_compile_args=["-O3", "-std=c99", "-fno-math-errno", "-ffp-contract=off"],
        ),
        # the OBJ reader's scanner (service/scene/meshfile.py falls back to numpy without it)
        Extension(
            "service.scene._objscan",
            sources=["service/scene/_objscan.c"],
            extra_compile_args=["-O3", "-std=c99", "-fno-math-errno"],
        ),
    ]
)
