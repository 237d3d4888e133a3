"""Fixtures shared by the whole suite: the OpenCL device; how the suite runs in parallel.

Kernels run for real on PoCL. The cache directory persists between runs
(``POCL_CACHE_DIR``, default ~/.cache/clfarm/pocl) so that only the first run
pays PoCL's compile time.

``scripts/test`` runs the suite in two processes (pytest-xdist, ``-n 2 --dist loadgroup``):
most farm tests wait (on leases, restarts, process start-ups), so the two share two cores.
Each test module is one unit of work, run whole by one process, so that a module-scoped farm
starts once (`pytest_collection_modifyitems` below gives every test its module's
``xdist_group`` unless the test names one itself: tests that need the machine to themselves
can share a group across modules). ``scripts/test -n 0`` runs in one process, as plain
``python -m pytest`` does.
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def device():
    from worker.device import default_device

    return default_device()


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under ``--dist loadgroup``: a test without an ``xdist_group`` mark takes its module's path as its group."""
    if config.getoption("dist", "no") != "loadgroup":
        return
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))
