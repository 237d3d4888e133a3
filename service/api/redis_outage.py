"""One log line when the API loses Redis, and one when it has it back (not one per request).

While Redis is unreachable every request that needs it answers 503 (service/api/app.py). The
first such error logs a WARNING naming the error; the ones after it are DEBUG. A watcher then
probes Redis every ``interval`` seconds (off the event loop: the farm's probe is a write, since a Redis out
of memory answers PING and refuses writes, which logged "back" and then the next failure again, once a second)
and logs at INFO when it answers again, so the console says when the farm recovered even if no request came in the meantime.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable

from ..protocol.connection import password_refused, refusal

log = logging.getLogger("clfarm.api")


class RedisOutage:
    def __init__(self, ping: Callable[[], bool], interval: float = 1.0):
        self.ping = ping
        self.interval = interval
        self.down = False
        self._watcher: asyncio.Task | None = None

    def failed(self, error: Exception) -> None:
        """A request hit ``error`` talking to Redis (called on the event loop)."""
        if self.down:
            log.debug("Redis error: %s", error)
            return
        self.down = True
        why = refusal(error)
        if why is not None:  # it answers, and refuses writes: the watcher's probe is a write, so this ends once they go in
            log.warning("%s: requests that need it answer 503 until it accepts writes again", why)
        else:
            log.warning("Redis is unreachable (%s): requests that need it answer 503 until it is back", password_refused(error) or error)
        self._watcher = asyncio.get_running_loop().create_task(self._watch())

    async def _watch(self) -> None:
        while True:
            await asyncio.sleep(self.interval)
            try:
                if await asyncio.to_thread(self.ping):
                    break
            except Exception:  # (still down: any redis-py error, a socket not there yet)
                continue
        self.down = False
        log.info("Redis is reachable again")
