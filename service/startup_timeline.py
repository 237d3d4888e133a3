"""A timeline of one `clfarm` process's phases, for finding its critical path.

With ``CLFARM_TIMELINE=1`` in the environment, `mark(name)` records the wall time since the
process started (the kernel's start time of this process, so the interpreter's own start-up
and the imports before the first mark count), the process's CPU seconds so far (every thread)
the CPU seconds of the thread that got there so far (on a loaded machine, where a thread waits for a
core, the work along a chain of one thread's marks) and its name; `report` prints them to stderr, one line each, when the process
ends (`clfarm render --in-process` calls it just before its early exit, service/cli.py). Without
the variable `mark` is a test of one global and nothing is kept.

    CLFARM_TIMELINE=1 clfarm render scene.json --spp 16 --in-process -o out.exr

prints lines such as ``timeline   0.412 s wall   0.398 CPU-s   0.390 thread CPU-s  MainThread  scene validated``.
"""

from __future__ import annotations

import os
import sys
import threading
import time

ENABLED = os.environ.get("CLFARM_TIMELINE", "") not in ("", "0")
_marks: list[tuple[float, float, float, str, str]] = []


def _process_start() -> float:
    """This process's start on `time.perf_counter`'s clock (CLOCK_MONOTONIC), from /proc's start
    time (in clock ticks since boot: 10 ms steps); elsewhere: this module's import."""
    now = time.perf_counter()
    try:
        with open("/proc/self/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
        started = int(fields[19]) / os.sysconf("SC_CLK_TCK")  # (field 22; two are before the name's ")")
        return now - (time.clock_gettime(time.CLOCK_BOOTTIME) - started)
    except (OSError, ValueError, IndexError, AttributeError):
        return now


_START = _process_start() if ENABLED else 0.0


def mark(name: str) -> None:
    """Record that the process got to ``name`` now (only with ``CLFARM_TIMELINE`` set)."""
    if ENABLED:
        _marks.append((time.perf_counter() - _START, time.process_time(), time.thread_time(), threading.current_thread().name, name))


def report() -> None:
    """Print the marks so far to stderr, in time order (only with ``CLFARM_TIMELINE`` set)."""
    if ENABLED:
        mark("exit")
        for wall, cpu, own, thread, name in sorted(_marks):
            print(f"timeline {wall:7.3f} s wall {cpu:7.3f} CPU-s {own:7.3f} thread CPU-s  {thread:<22} {name}", file=sys.stderr)


mark("cli: imports begin")  # (this module is service/cli.py's first import)
