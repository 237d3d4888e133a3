"""Fixtures shared by the whole suite: the OpenCL device and a scratch POCL cache.

Kernels run for real on PoCL. The cache directory persists between runs
(``POCL_CACHE_DIR``, default ~/.cache/clfarm/pocl) so that only the first run
pays PoCL's compile time.
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def device():
    from worker.device import default_device

    return default_device()
