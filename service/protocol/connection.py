"""Connecting to the queue's Redis, and what every part of `Queue` shares.

`connect` makes the client (timeouts and retries fitted to the farm's blocking
reads); `QueueClient` is the base of the queue's parts (`queue`, `accounting`,
`worker_registration`, `stats`): the client, the key prefix, the lease and the
registered scripts, and the Redis clock.
"""

from __future__ import annotations

from typing import Any

import redis
import redis.asyncio as aioredis
from redis.asyncio.retry import Retry as AsyncRetry
from redis.backoff import ExponentialBackoff
from redis.retry import Retry

from .keys import key
from .scripts import Scripts

# Blocking reads (doorbell, events) wait at most this long per call; the socket
# timeout must exceed it (redis-py's default of 5 s would cut a longer block).
MAX_BLOCK_SECONDS = 2.0
SOCKET_TIMEOUT = 15.0


def connect(url: str, *, asyncio: bool = False):
    """A Redis client for ``redis://``, ``rediss://`` or ``unix://`` URLs."""
    # Two quick retries ride out a dropped connection; callers back off longer themselves.
    retry = (AsyncRetry if asyncio else Retry)(ExponentialBackoff(cap=0.2, base=0.02), 2)
    kwargs: dict[str, Any] = dict(
        retry=retry,
        decode_responses=True,
        socket_timeout=SOCKET_TIMEOUT,
        socket_connect_timeout=3.0,
        health_check_interval=30,
    )
    if asyncio:
        return aioredis.Redis.from_url(url, **kwargs)
    return redis.Redis.from_url(url, **kwargs)


class QueueUnavailable(RuntimeError):
    """Redis cannot be reached (the caller backs off and retries)."""


class QueueClient:
    """The state every part of the queue works with (set by `Queue.__init__`)."""

    r: redis.Redis
    prefix: str
    lease_ms: int
    scripts: Scripts

    def _k(self, *parts: str) -> str:
        return key(self.prefix, *parts)

    # -- health -------------------------------------------------------------------------
    def ping(self) -> bool:
        return bool(self.r.ping())

    def now(self) -> float:
        """The Redis clock, seconds."""
        return int(self.scripts.now(args=[self.prefix])) / 1000.0
