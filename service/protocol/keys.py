"""The key and stream names of the farm in Redis: the only place that spells them in Python.

Keys (prefix ``p``, default ``clfarm``)::

    p:seq                      INCR: job sequence numbers (ordering, cursors)
    p:jobs                     ZSET job id by seq; p:jobs:<state> the same per state
    p:job:<id>                 HASH job fields, counts n_<tile state> (photon_n_<state>), <state>_at
                               times, stage, label:<kind>, after:<kind>, deps:<kind>, frames_gathering,
                               relink/relink_at/relinked/relinked_at (a pass over tasks whose stream entries
                               Redis lost: lua/lost_records.lua)
    p:job:<id>:frames          HASH a sequence's frame i: c:i last tile done, a:i assembled, pd:i photon tasks done
    p:job:<id>:tiles           HASH per tile N: s:N state, a:N attempts, f:N fence,
                               t:N ticket, w:N worker, e:N error, fw:N the worker all its
                               failures were on ("*": two or more), ts:N/te:N times,
                               sec:N seconds, p:N progress, x:N/xs:N entry id/stream
    p:job:<id>:photons         HASH the same per photon task N ((frame index * passes + pass) * photon_chunks + chunk)
    p:job:<id>:events          STREAM of job events (SSE)
    p:job:<id>:log             LIST of worker log lines (failures)
    p:job:<id>:tasklogs        HASH <kind>:<n>:<attempt> → JSON log of a failed task attempt (tile_logs)
    p:job:<id>:workerfails     HASH worker → failed tiles; p:job:<id>:blocklist SET
    p:job:<id>:finalize        STRING guard: "assembling" (with TTL) or "done"
    p:idem:<user>:<token>      STRING job id (idempotent submit: a client token is per user); p:token:<token>
                               the same from before users (the user default's)
    p:owner:<client>           SET job ids a client submitted (queued-jobs limit; pruned when counted)
    p:jobs:owner:<user>        ZSET job id by seq of one user's jobs (listing them is O(page));
                               p:owner-index "1" once the jobs from before users are in p:jobs:owner:default
    p:asset:<sha>:owners       SET users who uploaded the asset (who may read it and name it in a scene)
    p:session-secret           STRING random key of the dashboard's session cookies (SET NX by the first API)
    p:bands                    ZSET of priority levels that have task streams
    p:tasks:NNN                STREAM of tasks of priority NNN, group "workers"
    p:streams                  HASH task stream key → when it was made (ms; lua/lost_records.lua)
    p:doorbell                 STREAM rung on every enqueue; idle workers block on it
    p:workers                  ZSET worker id by last heartbeat (ms); p:worker:<id> HASH
    p:stats                    HASH tiles rendered, tile-seconds histogram; failures/retries/takeovers:<kind>,
                               h:<histogram>:le:<bound>|count|sum (farm_metrics)
    p:clock                    HASH the queue's heartbeat: seen (last script), grace_until, outages

All times come from the Redis clock (``TIME``), in milliseconds. The Lua scripts
(``lua/*.lua``) build the same names from the prefix they get as ``ARGV[1]``
(``jkey``, ``tkey``, ``band_key`` in ``lua/prelude.lua``).
"""

from __future__ import annotations

GROUP = "workers"
"""The one consumer group of every task stream; each worker is a consumer named by its id."""


def key(prefix: str, *parts: str) -> str:
    """``prefix:part:part...``, e.g. ``key("clfarm", "job", jid, "tiles")``."""
    return ":".join((prefix,) + parts)
