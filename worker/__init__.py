"""clfarm compute plane: OpenCL device setup, BVH, scene upload, integrators and film."""
