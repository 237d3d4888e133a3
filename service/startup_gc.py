"""The cyclic garbage collector paused while `clfarm` starts up.

Importing the CLI's dependencies (typer, rich, pydantic and the scene models, numpy) makes
~100k objects (modules, classes, functions, validators) that live as long as the process.
The collector's passes over them while they are made, a full collection among them, cost
~0.05 CPU-s of every command's start-up: ~10 % of the imports, measured on a warm
`clfarm render --in-process` (0.50 -> 0.44 CPU-s for the imports and the scene's validation,
medians of 4 interleaved). So service/cli.py imports this module first: when the import is
the process's own start-up (the `clfarm` script, or `python -m service.cli`), the collector
is off from here; `resume` (at the end of service/cli.py) freezes what was made meanwhile
(`gc.freeze`: those objects are never examined again, not even by full collections) and
turns it back on. Re-enabling it without the freeze only moves the cost to the next full
collection. Any other program that imports service.cli (a test, a script) keeps its
collector as it is: a freeze there would also keep any garbage it has not collected yet.

The imports that only some commands need come after that, inside the command: `render --in-process`
imports the scene models and builds the Scene validator (~70k more objects: the collector's passes over
them took ~0.03-0.05 CPU-s there) and then the worker's modules; `paused` pauses the collector around
them the same way.
"""

from __future__ import annotations

import contextlib
import gc
import os
import sys
from collections.abc import Iterator


def _is_startup() -> bool:
    """Whether this process is clfarm's command line starting: ``sys.argv[0]`` is the `clfarm`
    script, or service/cli.py itself (``python -m service.cli`` sets it to the module's path)."""
    argv0 = sys.argv[0] if sys.argv else ""
    parts = os.path.normpath(argv0).split(os.sep)
    return os.path.basename(argv0) == "clfarm" or parts[-2:] == ["service", "cli.py"]


STARTUP = _is_startup()
PAUSED = gc.isenabled() and STARTUP
if PAUSED:
    gc.disable()


def resume() -> None:
    """Freeze the start-up's objects and turn the collector back on (once; nothing when it was not paused)."""
    global PAUSED
    if PAUSED:
        PAUSED = False
        gc.freeze()
        gc.enable()


@contextlib.contextmanager
def paused() -> Iterator[None]:
    """The collector paused inside the block, and what the block made frozen after it, as for the
    CLI's own imports (only in clfarm's start-up, and only when the collector is on)."""
    if not (STARTUP and gc.isenabled()):
        yield
        return
    gc.disable()
    try:
        yield
    finally:
        gc.freeze()
        gc.enable()
