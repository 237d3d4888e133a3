"""Work over an array's rows in two halves at once: one on a helper thread, one on the caller's.

For the preparation's big memory-bound numpy passes (a mesh's corner gather, the device's
vertex rows) at moments when the other core is idle: numpy lets the GIL go in these loops,
so the halves run side by side. Each row is computed by the same operation as in one pass,
so the result is the same, bit for bit; only arrays of at least `MIN_ROWS` rows are split
(a thread's start costs more than a small pass).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

MIN_ROWS = 1 << 17


def in_halves(n: int, work: Callable[[slice], None]) -> None:
    """``work(rows)`` over ``slice(0, n)``: in two halves at once when ``n >= MIN_ROWS``. An
    exception in either half is raised here (the first half's if both raise), after both end."""
    if n < MIN_ROWS:
        work(slice(0, n))
        return
    mid = n // 2
    failed: list[BaseException] = []

    def first() -> None:
        try:
            work(slice(0, mid))
        except BaseException as e:  # (raised on the caller's thread below)
            failed.append(e)

    helper = threading.Thread(target=first, name="clfarm-row-half", daemon=True)
    helper.start()
    try:
        work(slice(mid, n))
    finally:
        helper.join()
    if failed:
        raise failed[0]
