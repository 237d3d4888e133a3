"""The log records of each task a worker works on, kept until the task ends.

`TaskLogCapture` is a logging handler on the root logger. A thread that
works on a task (the main thread rendering it, the upload thread sending its
result) says so with ``with capture.task(key):``; every record that thread
logs meanwhile, from any logger (ours, pyopencl's), is kept under the task's
key, formatted as text. When the task fails the worker takes its lines
(`pop`) and stores them with the failure (`service.protocol.tile_logs`), so
``GET /v1/jobs/{id}/tiles/{n}/log`` shows what happened to that tile and to
no other; when it succeeds the lines are dropped. A few tasks at most are in
hand at once (rendering, waiting, uploading); the oldest buffers beyond
`MAX_TASKS` are dropped, and each keeps its last `MAX_LINES` lines.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections import OrderedDict, deque
from collections.abc import Hashable, Iterator

from service.logging_setup import TEXT_FORMAT

MAX_TASKS = 8
MAX_LINES = 200


class TaskLogCapture(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.NOTSET)
        self.setFormatter(logging.Formatter(TEXT_FORMAT))
        self._local = threading.local()
        self._buffers: OrderedDict[Hashable, deque[str]] = OrderedDict()
        self._buffers_lock = threading.Lock()

    @contextlib.contextmanager
    def task(self, key: Hashable) -> Iterator[None]:
        """Records this thread logs inside the block belong to task ``key``."""
        previous = getattr(self._local, "key", None)
        self._local.key = key
        try:
            yield
        finally:
            self._local.key = previous

    def emit(self, record: logging.LogRecord) -> None:
        key = getattr(self._local, "key", None)
        if key is None:
            return
        line = self.format(record)
        with self._buffers_lock:
            lines = self._buffers.get(key)
            if lines is None:
                lines = self._buffers[key] = deque(maxlen=MAX_LINES)
                while len(self._buffers) > MAX_TASKS:
                    self._buffers.popitem(last=False)
            lines.append(line)

    def pop(self, key: Hashable) -> list[str]:
        """The lines of task ``key`` (and forget them)."""
        with self._buffers_lock:
            return list(self._buffers.pop(key, ()))
