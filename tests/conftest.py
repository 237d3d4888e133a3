"""Fixtures shared by the whole suite: the OpenCL device; how the suite runs in parallel.

Kernels run for real on PoCL. The cache directory persists between runs
(``POCL_CACHE_DIR``, default ~/.cache/clfarm/pocl) so that only the first run
pays PoCL's compile time.

``scripts/test`` runs the suite in two processes (pytest-xdist, ``-n 2 --dist loadfile``):
most farm tests wait (on leases, restarts, process start-ups), so the two share two cores.
Each test module is one unit of work, run whole by one process, so that a module-scoped farm
starts once (``loadfile``; under ``--dist loadgroup`` `pytest_collection_modifyitems` below gives
every test its module's ``xdist_group`` unless the test names one itself). ``scripts/test -n 0`` runs in one process,
as plain ``python -m pytest`` does.
"""

from __future__ import annotations

import collections
import os

import pytest


@pytest.fixture(scope="session")
def device():
    from worker.device import default_device

    return default_device()


@pytest.hookimpl(trylast=True)  # after the terminal reporter is made
def pytest_configure(config: pytest.Config) -> None:
    # The CLI's rich console wraps its messages at COLUMNS (80 where there is no terminal), cutting
    # a long path mid-name: a test reading a file name in a subprocess's stderr would then depend on
    # how long its temporary folder's path is (longer under xdist: .../popen-gw0/...). The suite's
    # subprocesses get a wide console; pytest's own output keeps the width it has.
    reporter = config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter._tw.fullwidth = reporter._tw.fullwidth
    os.environ["COLUMNS"] = "400"


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    unique_node_ids(items)
    if config.getoption("dist", "no") == "loadgroup":
        for item in items:
            if item.get_closest_marker("xdist_group") is None:
                item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))


def unique_node_ids(items: list[pytest.Item]) -> None:
    """Give each test an id of its own: xdist sends tests to its processes by id, and of several
    that share one it runs one, silently. Under pytest 9 schemathesis' generated tests
    (tests/test_api_fuzz.py) share one: ``test_x`` by id, ``test_x[GET /v1/jobs]`` by name;
    they take their names as ids. Tests that still share an id stop the run."""
    counts = collections.Counter(item.nodeid for item in items)
    for item in items:
        if counts[item.nodeid] > 1 and item.name != item.nodeid.rsplit("::", 1)[-1]:
            named = f"{item.nodeid.rsplit('::', 1)[0]}::{item.name}"
            if isinstance(getattr(item, "_id", None), str) or not hasattr(item, "_id"):
                item._nodeid = named  # pytest 8 keeps the id as a string
            else:
                item._id = type(item._id).parse(named)  # pytest 9: a NodeId, made from the base name
    shared = [nodeid for nodeid, n in collections.Counter(item.nodeid for item in items).items() if n > 1]
    if shared:
        raise pytest.UsageError(f"tests share an id (xdist would run only one of each): {shared[:5]}")
