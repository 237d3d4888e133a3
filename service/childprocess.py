"""How the local farm starts its child processes (the private Redis, the API, the workers).

`farm_child` runs in each child between fork and exec: the child gets its own
session (Ctrl-C in the terminal reaches only `clfarm up`, which then stops the
children in order), is sent SIGTERM when its parent dies (Linux's
PR_SET_PDEATHSIG, so not even ``kill -9`` of `clfarm up` leaves a child
behind), and creates its files 0600 and folders 0700 (umask 077).
"""

from __future__ import annotations

import ctypes
import os
import signal

_PR_SET_PDEATHSIG = 1
PRIVATE_UMASK = 0o077


def farm_child() -> None:  # runs in the child before exec
    os.setsid()
    os.umask(PRIVATE_UMASK)
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass  # not Linux: children outlive a parent killed with -9
