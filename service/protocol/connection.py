"""Connecting to the queue's Redis, and what every part of `Queue` shares.

`connect` makes the client (timeouts and retries fitted to the farm's blocking
reads); `QueueClient` is the base of the queue's parts (`queue`, `accounting`,
`worker_registration`, `stats`): the client, the key prefix, the lease and the
registered scripts, and the Redis clock.
"""

from __future__ import annotations

import re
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


# The replies of a Redis that answers but refuses writes for now, as a plain command's error code or, inside a
# script, as the "-CODE ..." of the call that failed ("Error running script ...: @user_script:262: -OOM command not
# allowed ..."), which redis-py leaves a plain ResponseError. Each ends once an operator (or Redis) fixes the cause.
_REFUSALS = {
    "OOM": "Redis is out of memory (its maxmemory is reached, with a policy of noeviction): raise maxmemory or free memory",
    "MISCONF": "Redis refuses writes: it failed to save its snapshot (MISCONF: check the disk of its dump directory)",
    "READONLY": "Redis refuses writes: it is a read-only replica (a failover in progress?)",
    "BUSY": "Redis is busy running a script",
    "LOADING": "Redis is loading its data set",
    "MASTERDOWN": "Redis lost its link to its master",
    "NOREPLICAS": "Redis has not enough good replicas to accept writes",
    "TRYAGAIN": "Redis asks to try again",
    "CLUSTERDOWN": "the Redis cluster is down",
}
_REFUSAL_CODE = re.compile(r"(?:^|: -)(" + "|".join(_REFUSALS) + r")\b")


def refusal(error: BaseException) -> str | None:
    """What a Redis error means where it is one that lasts only until Redis is well again (out of memory,
    MISCONF, a read-only replica, loading...): the reason to show, or None for any other error. Callers that
    wait out an outage wait these out too: a worker or an assembly that gave up on one lost work that could finish."""
    if not isinstance(error, redis.ResponseError):
        return None
    # (redis-py takes the code off the message of a plain command's OOM and READONLY: their classes say it)
    mapped = {redis.exceptions.OutOfMemoryError: "OOM", redis.exceptions.ReadOnlyError: "READONLY"}.get(type(error))
    found = _REFUSAL_CODE.search(str(error))
    code = mapped or (found.group(1) if found else None)
    return f"{_REFUSALS[code]} ({error})" if code else None


def password_refused(error: BaseException) -> str | None:
    """What an error means where it is Redis refusing the farm's password (it was started again with another one), or
    None. It is an unreachable Redis as far as waiting goes (redis-py's AuthenticationError is a ConnectionError); this
    names it for the API's 503 and log: before, a submit answered `Redis is unavailable: invalid username-password
    pair or user is disabled.`, which does not say whose."""
    if not isinstance(error, redis.AuthenticationError):
        return None
    return (
        "Redis refuses the farm's password (CLFARM_REDIS_PASSWORD, or the one in CLFARM_REDIS_URL; Redis started again "
        f"with another requirepass?) ({error})"
    )


def unavailable_for_now(error: BaseException) -> bool:
    """True for an error that says Redis cannot do it for now (unreachable, timed out, or a `refusal`)."""
    return isinstance(error, (redis.ConnectionError, redis.TimeoutError, QueueUnavailable)) or refusal(error) is not None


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

    def writable(self) -> bool:
        """Redis answers and accepts a write: a full (OOM) Redis answers PING yet refuses every write (a
        `refusal`), so a PING cannot say that an outage of the farm's writes is over."""
        return bool(self.r.set(self._k("write-probe"), "1", px=10_000))

    def now(self) -> float:
        """The Redis clock, seconds."""
        return int(self.scripts.now(args=[self.prefix])) / 1000.0
