"""service/startup_gc.py: the collector is paused while `clfarm` starts, then the start-up's
objects are frozen and it runs again; a program that only imports service.cli keeps its own."""

from __future__ import annotations

import os
import subprocess
import sys

from farm_fixtures import REPO

from service.localfarm import python_env

# `python -m service.cli --version` (runpy sets sys.argv[0] to the module's path, as -m does), then the collector's state
AS_MAIN = (
    "import gc, runpy, sys\n"
    "sys.argv = ['x', '--version']\n"
    "try:\n"
    "    runpy.run_module('service.cli', run_name='__main__', alter_sys=True)\n"
    "except SystemExit:\n"
    "    pass\n"
    "print(gc.get_freeze_count(), gc.isenabled())\n"
)
AS_IMPORT = "import gc\nimport service.cli\nprint(gc.get_freeze_count(), gc.isenabled())\n"


def _run(code: str, argv0: str | None = None) -> tuple[int, bool]:
    if argv0 is not None:  # the `clfarm` script's own name in sys.argv[0]
        code = f"import sys\nsys.argv = [{argv0!r}, '--version']\n" + code.replace("sys.argv = ['x', '--version']\n", "")
    env = python_env(dict(os.environ))
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=REPO, timeout=60)
    assert r.returncode == 0, r.stderr
    frozen, enabled = r.stdout.strip().splitlines()[-1].split()
    return int(frozen), enabled == "True"


def test_the_cli_as_the_process_freezes_its_start_up_and_collects_again():
    frozen, enabled = _run(AS_MAIN)
    assert frozen > 10_000 and enabled  # (typer, rich, pydantic, the settings: ~60k objects)


def test_the_clfarm_script_is_a_start_up_too():
    frozen, enabled = _run(AS_IMPORT, argv0="/some/venv/bin/clfarm")
    assert frozen > 10_000 and enabled


def test_importing_the_cli_elsewhere_leaves_the_collector_alone():
    assert _run(AS_IMPORT) == (0, True)
    # a program that turned it off keeps it off
    frozen, enabled = _run("import gc\ngc.disable()\n" + AS_IMPORT.replace("import gc\n", ""))
    assert (frozen, enabled) == (0, False)


# a command's own imports in the start-up (`render --in-process`: the scene models, the worker): paused, then frozen
PAUSED_BLOCK = (
    "import gc\n"
    "from service import startup_gc\n"
    "startup_gc.resume()\n"  # (as service/cli.py does once imported)
    "before = gc.get_freeze_count()\n"
    "with startup_gc.paused():\n"
    "    inside = gc.isenabled()\n"
    "    made = [[i] for i in range(5000)]\n"
    "print(inside, gc.get_freeze_count() - before >= 5000, gc.isenabled())\n"
    "print(0, True)\n"
)


def _paused_block(argv0: str) -> list[str]:
    code = f"import sys\nsys.argv = [{argv0!r}, 'render']\n" + PAUSED_BLOCK
    r = subprocess.run([sys.executable, "-c", code], env=python_env(dict(os.environ)), capture_output=True, text=True, cwd=REPO, timeout=60)
    assert r.returncode == 0, r.stderr
    return r.stdout.split()[:3]


def test_a_commands_imports_in_the_start_up_are_paused_then_frozen():
    assert _paused_block("/some/venv/bin/clfarm") == ["False", "True", "True"]


def test_outside_the_start_up_a_paused_block_leaves_the_collector_alone():
    assert _paused_block("x") == ["True", "False", "True"]
