"""The Redis protocol of the farm: the only module that knows the key and stream names.

Design
------
*Tasks* (one per tile) are entries ``{job, tile, ticket}`` of Redis Streams read
through one consumer group, ``workers``; each worker is a consumer named by
its id. Delivery is at-least-once: an entry stays in the group's pending list
(PEL) of its worker until the API has stored the tile's result and XACKs it.

*Priorities* are one stream per priority level, ``{p}:tasks:NNN`` (0–100),
created when first used and listed in the sorted set ``{p}:bands``. A claim
is one Lua script that walks the bands from the highest priority down and, in
each, first takes over an expired task (XAUTOCLAIM) and then reads a new one
(XREADGROUP ``>``): streams are FIFO, so one stream per level serves
priorities strictly in order and jobs of equal priority first come first
served, with a single round trip per claim and no separate index to keep
consistent with the streams. (A single stream plus a sorted-set index would
need its own claim bookkeeping and could not use XAUTOCLAIM per priority.)

*Leases*: a worker renews its lease on a task by XCLAIM-ing its own entry
(JUSTID), which resets the entry's idle time; any worker's next claim takes
over (XAUTOCLAIM) an entry idle for longer than the lease.

*Fencing*: every claim (new or takeover) increments the tile's fence token
``f:N``; renew, result upload, failure and release all carry the token and
are refused once it has moved on, so a worker presumed dead can neither ack
nor overwrite the state of the worker that took over. (Its tile EXR, written
before the check, is identical under the counter-based RNG.)

*Tickets*: each time a tile is enqueued (submit, retry, requeue) its ticket
``t:N`` increments and the entry carries it; a claim drops entries whose
ticket is not current, or whose job is no longer active (cancelled, failed,
deleted), so a stale entry never reaches a kernel. Cancel, failure and delete
also XDEL the undelivered entries of the job's unfinished tiles (the tile
hash remembers each tile's entry), so the queue depth stays true.

*Task kinds and dependencies*: a job's tasks are tiles and, for photon
mapping, photon tasks (kind ``photon``); an entry carries its ``kind`` and
every script above works on any kind alike (per-kind hash ``:<kind>s``,
counts ``n_<state>`` for tiles and ``<kind>_n_<state>`` for the others). A
kind D submitted ``after`` a kind K starts with its tasks ``waiting`` (no
stream entry) and ``deps:D`` = K's task count in the job hash; the
completion script that marks a K task done decrements it, and the one that
takes it to 0 enqueues every waiting D task in the same atomic step and
moves the job's ``stage`` on (event ``stage``). A duplicate completion is
answered before the counter is touched, so it counts each task once; retry
puts unfinished D tasks back to ``waiting`` while ``deps:D`` > 0.

*Finalize* happens once: the completion script that takes the done counts of
every kind to their task counts moves the job to ``assembling`` and SET-NX-es ``:finalize`` with a
TTL; the API instance that got it assembles and calls `finish_assembly`. If
that API dies, the TTL lapses and `recover_assembly` (run by every API
periodically) hands the job to exactly one API again; ``done`` is set once.

Keys (prefix ``p``, default ``clfarm``)::

    p:seq                      INCR: job sequence numbers (ordering, cursors)
    p:jobs                     ZSET job id by seq; p:jobs:<state> the same per state
    p:job:<id>                 HASH job fields, counts n_<tile state> (photon_n_<state>), <state>_at
                               times, stage, label:<kind>, after:<kind>, deps:<kind>
    p:job:<id>:tiles           HASH per tile N: s:N state, a:N attempts, f:N fence,
                               t:N ticket, w:N worker, e:N error, ts:N/te:N times,
                               sec:N seconds, p:N progress, x:N/xs:N entry id/stream
    p:job:<id>:photons         HASH the same per photon task N (pass * photon_chunks + chunk)
    p:job:<id>:events          STREAM of job events (SSE)
    p:job:<id>:log             LIST of worker log lines (failures)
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
    p:doorbell                 STREAM rung on every enqueue; idle workers block on it
    p:workers                  ZSET worker id by last heartbeat (ms); p:worker:<id> HASH
    p:stats                    HASH tiles rendered, tile-seconds histogram

All times come from the Redis clock (``TIME``), in milliseconds.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import redis
import redis.asyncio as aioredis
from redis.asyncio.retry import Retry as AsyncRetry
from redis.backoff import ExponentialBackoff
from redis.retry import Retry

from ..jobs import Job, JobList, JobState, PhotonTaskInfo, TileCounts, TileInfo, TileState, WorkerInfo
from ..users import owner_name

GROUP = "workers"
TILE_SECONDS_BUCKETS = (0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 600.0)

# Blocking reads (doorbell, events) wait at most this long per call; the socket
# timeout must exceed it (redis-py's default of 5 s would cut a longer block).
MAX_BLOCK_SECONDS = 2.0
SOCKET_TIMEOUT = 15.0


def connect(url: str, *, asyncio: bool = False):
    """A Redis client for ``redis://``, ``rediss://`` or ``unix://`` URLs."""
    # Two quick retries ride out a dropped connection; callers back off longer themselves.
    retry = (AsyncRetry if asyncio else Retry)(ExponentialBackoff(cap=0.2, base=0.02), 2)
    kwargs = dict(
        retry=retry,
        decode_responses=True,
        socket_timeout=SOCKET_TIMEOUT,
        socket_connect_timeout=3.0,
        health_check_interval=30,
    )
    if asyncio:
        return aioredis.Redis.from_url(url, **kwargs)
    return redis.Redis.from_url(url, **kwargs)


# -- Lua ----------------------------------------------------------------------------
# Every script gets the key prefix as ARGV[1]. Shared helpers come first.
_PRELUDE = r"""
local P = ARGV[1]
local T = redis.call('TIME')
local NOW = tonumber(T[1]) * 1000 + math.floor(tonumber(T[2]) / 1000)
local function jkey(jid) return P .. ':job:' .. jid end
local function tkey(jid, kind) return P .. ':job:' .. jid .. ':' .. (kind or 'tile') .. 's' end
-- Task kinds, prerequisites first. Tiles keep the historical field names.
local KINDS = {'photon', 'tile'}
local function cfield(kind, state) return (kind == 'tile' and 'n_' or kind .. '_n_') .. state end
local function total_field(kind) return kind == 'tile' and 'tiles' or kind .. '_tasks' end
local function total_of(jid, kind) return tonumber(redis.call('HGET', P .. ':job:' .. jid, total_field(kind)) or '0') end
local function task_name(kind, n) return (kind == 'tile' and 'tile ' or kind .. ' task ') .. n end
-- Event fields naming a task: {tile = n} for tiles, {kind = k, task = n} otherwise.
local function ev(kind, n, t)
  if kind == 'tile' then t.tile = tonumber(n) else t.kind = kind; t.task = tonumber(n) end
  return t
end
local function band_key(pri) return P .. ':tasks:' .. string.format('%03d', tonumber(pri)) end

local function emit(jid, kind, data)
  redis.call('XADD', jkey(jid) .. ':events', 'MAXLEN', '~', '10000', '*', 'type', kind, 'data', cjson.encode(data))
end

local function set_state(jid, state)
  local jk = jkey(jid)
  local old = redis.call('HGET', jk, 'state')
  if old == state then return end
  local seq = redis.call('HGET', jk, 'seq')
  if old then redis.call('ZREM', P .. ':jobs:' .. old, jid) end
  redis.call('ZADD', P .. ':jobs:' .. state, seq, jid)
  redis.call('HSET', jk, 'state', state, state .. '_at', NOW)
  emit(jid, 'state', {state = state, previous = old or cjson.null})
end

local function task_state(jid, kind, n, new)
  local tk = tkey(jid, kind)
  local old = redis.call('HGET', tk, 's:' .. n)
  if old == new then return old end
  if old then redis.call('HINCRBY', jkey(jid), cfield(kind, old), -1) end
  redis.call('HINCRBY', jkey(jid), cfield(kind, new), 1)
  redis.call('HSET', tk, 's:' .. n, new)
  return old
end

local function ensure_band(pri)
  local sk = band_key(pri)
  redis.pcall('XGROUP', 'CREATE', sk, 'workers', '0', 'MKSTREAM')
  redis.call('ZADD', P .. ':bands', pri, pri)
  return sk
end

local function enqueue(jid, kind, n, sk)
  local tk = tkey(jid, kind)
  local ticket = redis.call('HINCRBY', tk, 't:' .. n, 1)
  local id = redis.call('XADD', sk, '*', 'job', jid, 'kind', kind, 'tile', n, 'ticket', ticket)
  task_state(jid, kind, n, 'queued')
  redis.call('HSET', tk, 'x:' .. n, id, 'xs:' .. n, sk)
  redis.call('HDEL', tk, 'w:' .. n, 'p:' .. n)
end

local function ring()
  redis.call('XADD', P .. ':doorbell', 'MAXLEN', '~', '100', '*', 'r', '1')
end

local function drop_entry(sk, id)
  redis.call('XACK', sk, 'workers', id)
  redis.call('XDEL', sk, id)
end

local function owns(sk, id, worker)
  local p = redis.call('XPENDING', sk, 'workers', id, id, 1)
  return #p > 0 and p[1][2] == worker
end

-- Remove the task entries of unfinished tiles that no worker holds (a held one
-- is dropped by its worker's release, or at takeover, since its job is over).
local function purge(jid)
  for _, kind in ipairs(KINDS) do
    local tk = tkey(jid, kind)
    for n = 0, total_of(jid, kind) - 1 do
      local id, sk = redis.call('HGET', tk, 'x:' .. n), redis.call('HGET', tk, 'xs:' .. n)
      if id and sk and #redis.call('XPENDING', sk, 'workers', id, id, 1) == 0 then redis.call('XDEL', sk, id) end
    end
  end
end

-- Tasks neither done nor failed (waiting ones too) stop: the job has ended without them.
local function abandon(jid)
  purge(jid)
  for _, kind in ipairs(KINDS) do
    local tk = tkey(jid, kind)
    for n = 0, total_of(jid, kind) - 1 do
      local s = redis.call('HGET', tk, 's:' .. n)
      if s ~= 'done' and s ~= 'failed' then task_state(jid, kind, n, 'cancelled') end
    end
  end
end

local function fail_job(jid, msg)
  redis.call('HSET', jkey(jid), 'error', msg)
  set_state(jid, 'failed')
  abandon(jid)
  emit(jid, 'error', {message = msg})
end

local function fail_task(jid, kind, n, msg)
  task_state(jid, kind, n, 'failed')
  redis.call('HSET', tkey(jid, kind), 'e:' .. n, msg, 'te:' .. n, NOW)
  fail_job(jid, msg)
end

-- Dependencies: enqueue every waiting task of `kind` and move the job's stage on.
local function open_kind(jid, kind)
  local jk, tk = jkey(jid), tkey(jid, kind)
  local sk = ensure_band(redis.call('HGET', jk, 'priority'))
  local total = total_of(jid, kind)
  for n = 0, total - 1 do
    if redis.call('HGET', tk, 's:' .. n) == 'waiting' then enqueue(jid, kind, n, sk) end
  end
  local stage = redis.call('HGET', jk, 'label:' .. kind) or kind
  redis.call('HSET', jk, 'stage', stage)
  emit(jid, 'stage', {stage = stage, kind = kind, tasks = total})
  ring()
end

-- A task of `kind` is done (once per task): the kinds after it count it off.
local function prerequisite_done(jid, kind)
  local jk = jkey(jid)
  for _, d in ipairs(KINDS) do
    if redis.call('HGET', jk, 'after:' .. d) == kind and redis.call('HINCRBY', jk, 'deps:' .. d, -1) == 0 then
      open_kind(jid, d)
    end
  end
end

local function log_lines(jid, lines)
  local lk = jkey(jid) .. ':log'
  for _, line in ipairs(lines) do redis.call('RPUSH', lk, line) end
  redis.call('LTRIM', lk, -200, -1)
end

local function active(state) return state == 'queued' or state == 'running' end

-- The user a stored owner names: jobs from before users ('token:<hash>', 'addr:<host>', none) are default's.
local function owner_of(o)
  if not o or o == '' or string.find(o, ':', 1, true) then return 'default' end
  return o
end
"""

_SUBMIT = r"""
-- ARGV: P, jid, priority, stages (JSON [{kind, tasks, label, after?}], prerequisites first), client_token, field, value, ...
-- (the field 'owner' is the submitting user: the client token is an idempotency key per user)
local jid, pri, stages, token = ARGV[2], tonumber(ARGV[3]), cjson.decode(ARGV[4]), ARGV[5]
local owner = ''
for i = 6, #ARGV, 2 do if ARGV[i] == 'owner' then owner = ARGV[i + 1] end end
local user = owner_of(owner)
local idem = P .. ':idem:' .. user .. ':' .. token
if token ~= '' then
  local existing = redis.call('GET', idem)
  if not existing and user == 'default' then existing = redis.call('GET', P .. ':token:' .. token) end  -- from before users
  if existing then return {'exists', existing} end
end
local jk = jkey(jid)
local seq = redis.call('INCR', P .. ':seq')
redis.call('HSET', jk, 'id', jid, 'seq', seq, 'priority', pri, 'tiles', 0, 'created_at', NOW,
  'n_queued', 0, 'n_rendering', 0, 'n_done', 0, 'n_failed', 0, 'n_cancelled', 0)
for i = 6, #ARGV, 2 do redis.call('HSET', jk, ARGV[i], ARGV[i + 1]) end
if token ~= '' then
  redis.call('SET', idem, jid)
  redis.call('HSET', jk, 'client_token', token, 'idem_key', idem)
end
redis.call('ZADD', P .. ':jobs', seq, jid)
redis.call('ZADD', P .. ':jobs:owner:' .. user, seq, jid)
set_state(jid, 'queued')
local sk = ensure_band(pri)
local stage = nil
for _, st in ipairs(stages) do
  local kind, count = st['kind'], tonumber(st['tasks'])
  redis.call('HSET', jk, total_field(kind), count, 'label:' .. kind, st['label'] or kind)
  local waits = 0
  if type(st['after']) == 'string' then
    waits = total_of(jid, st['after'])
    redis.call('HSET', jk, 'after:' .. kind, st['after'], 'deps:' .. kind, waits)
  end
  for n = 0, count - 1 do
    if waits > 0 then task_state(jid, kind, n, 'waiting') else enqueue(jid, kind, n, sk) end
  end
  if waits == 0 and count > 0 and not stage then stage = st['label'] or kind end
end
redis.call('HSET', jk, 'stage', stage or '')
ring()
return {'created', jid}
"""

_CLAIM = r"""
-- ARGV: P, worker, lease_ms, max_attempts, scan
local worker, lease_ms, max_attempts, scan = ARGV[2], ARGV[3], tonumber(ARGV[4]), tonumber(ARGV[5])
local blocked = {}

local function adopt(sk, e, takeover)
  local id, arr = e[1], e[2]
  local f = {}
  for i = 1, #arr, 2 do f[arr[i]] = arr[i + 1] end
  local jid, kind, n, ticket = f['job'], f['kind'] or 'tile', f['tile'], f['ticket']
  local jk, tk = jkey(jid), tkey(jid, kind)
  local state = redis.call('HGET', jk, 'state')
  local ts = redis.call('HGET', tk, 's:' .. n)
  if not active(state) or redis.call('HGET', tk, 't:' .. n) ~= ticket or ts == 'done' or ts == 'failed' then
    drop_entry(sk, id)
    return nil
  end
  if redis.call('SISMEMBER', jk .. ':blocklist', worker) == 1 then
    table.insert(blocked, {sk, id, arr, jid, n, kind})
    return nil
  end
  local prev = redis.call('HGET', tk, 'w:' .. n)
  local attempts = redis.call('HINCRBY', tk, 'a:' .. n, 1)
  if takeover then
    emit(jid, 'takeover', ev(kind, n, {worker = worker, previous = prev or cjson.null, attempt = attempts}))
    log_lines(jid, {task_name(kind, n) .. ': worker ' .. (prev or '?') .. ' stopped renewing its lease; taken over by ' .. worker})
    if attempts > max_attempts then
      drop_entry(sk, id)
      fail_task(jid, kind, n, task_name(kind, n) .. ': its worker stopped renewing the lease on each of ' .. (attempts - 1) ..
        ' attempts (last: ' .. (prev or '?') .. ')')
      return nil
    end
  end
  local fence = redis.call('HINCRBY', tk, 'f:' .. n, 1)
  task_state(jid, kind, n, 'rendering')
  redis.call('HSET', tk, 'w:' .. n, worker, 'ts:' .. n, NOW, 'x:' .. n, id, 'xs:' .. n, sk)
  redis.call('HDEL', tk, 'p:' .. n)
  if state == 'queued' then set_state(jid, 'running') end
  emit(jid, kind, ev(kind, n, {state = 'rendering', worker = worker, attempt = attempts}))
  return {sk, id, jid, n, tostring(fence), tostring(attempts), ticket, kind}
end

local result = nil
for _, b in ipairs(redis.call('ZREVRANGE', P .. ':bands', 0, -1)) do
  local sk = band_key(b)
  for i = 1, scan do
    local ac = redis.call('XAUTOCLAIM', sk, 'workers', worker, lease_ms, '0-0', 'COUNT', 1)
    if #ac[2] == 0 or not ac[2][1] then break end
    result = adopt(sk, ac[2][1], true)
    if result then break end
  end
  if result then break end
  for i = 1, scan do
    local rd = redis.call('XREADGROUP', 'GROUP', 'workers', worker, 'COUNT', 1, 'STREAMS', sk, '>')
    if not rd then break end
    result = adopt(sk, rd[1][2][1], false)
    if result then break end
  end
  if result then break end
  if redis.call('XLEN', sk) == 0 then redis.call('ZREM', P .. ':bands', b) end
end
-- Tasks of jobs this worker is blocklisted for go back, behind the others.
for _, bl in ipairs(blocked) do
  drop_entry(bl[1], bl[2])
  redis.call('HSET', tkey(bl[4], bl[6]), 'x:' .. bl[5], redis.call('XADD', bl[1], '*', unpack(bl[3])))
end
if result then return result end
local last = redis.call('XREVRANGE', P .. ':doorbell', '+', '-', 'COUNT', 1)
return {'', last[1] and last[1][1] or '0-0'}
"""

_RENEW = r"""
-- ARGV: P, worker, jid, n, fence, sk, id, progress, kind
local worker, jid, n, fence, sk, id, progress = ARGV[2], ARGV[3], ARGV[4], ARGV[5], ARGV[6], ARGV[7], ARGV[8]
local tk = tkey(jid, ARGV[9])
if redis.call('HGET', tk, 'f:' .. n) ~= fence or not owns(sk, id, worker) then return 'lost' end
redis.call('XCLAIM', sk, 'workers', worker, 0, id, 'JUSTID')
if progress ~= '' then redis.call('HSET', tk, 'p:' .. n, progress) end
if not active(redis.call('HGET', jkey(jid), 'state')) then return 'cancelled' end
return 'ok'
"""

_COMPLETE = r"""
-- ARGV: P, jid, n, fence, worker, seconds, finalize_ttl_ms, kind, bucket bounds...
local jid, n, fence, worker, seconds, ttl, kind = ARGV[2], ARGV[3], ARGV[4], ARGV[5], tonumber(ARGV[6]), ARGV[7], ARGV[8]
local jk, tk = jkey(jid), tkey(jid, kind)
local state = redis.call('HGET', jk, 'state')
if not state then return {'gone'} end
local ts = redis.call('HGET', tk, 's:' .. n)
if ts == 'done' then return {'duplicate'} end
if not active(state) then return {'gone'} end
if ts ~= 'rendering' or redis.call('HGET', tk, 'f:' .. n) ~= fence then return {'stale'} end
local sk, id = redis.call('HGET', tk, 'xs:' .. n), redis.call('HGET', tk, 'x:' .. n)
if sk and id then drop_entry(sk, id) end
task_state(jid, kind, n, 'done')
redis.call('HSET', tk, 'te:' .. n, NOW, 'sec:' .. n, ARGV[6], 'w:' .. n, worker)
redis.call('HDEL', tk, 'x:' .. n, 'xs:' .. n, 'p:' .. n)
if kind == 'tile' then
  if redis.call('EXISTS', P .. ':worker:' .. worker) == 1 then
    redis.call('HINCRBY', P .. ':worker:' .. worker, 'tiles_done', 1)
  end
  local st = P .. ':stats'
  redis.call('HINCRBY', st, 'tiles_rendered', 1)
  redis.call('HINCRBYFLOAT', st, 'tile_seconds_sum', ARGV[6])
  for i = 9, #ARGV do
    if seconds <= tonumber(ARGV[i]) then redis.call('HINCRBY', st, 'le:' .. ARGV[i], 1) end
  end
end
local done, total = tonumber(redis.call('HGET', jk, cfield(kind, 'done'))), total_of(jid, kind)
emit(jid, kind, ev(kind, n, {state = 'done', worker = worker, seconds = seconds, done = done, total = total}))
prerequisite_done(jid, kind)
local finished = true
for _, k in ipairs(KINDS) do
  if tonumber(redis.call('HGET', jk, cfield(k, 'done')) or '0') < total_of(jid, k) then finished = false end
end
if finished and redis.call('SET', jk .. ':finalize', 'assembling', 'NX', 'PX', ttl) then
  set_state(jid, 'assembling')
  return {'finalize', tostring(done), tostring(total)}
end
return {'ok', tostring(done), tostring(total)}
"""

_FAIL = r"""
-- ARGV: P, worker, jid, n, fence, sk, id, error, lines_json, max_attempts, blocklist_after, lease_ms, kind
local worker, jid, n, fence, sk, id, err = ARGV[2], ARGV[3], ARGV[4], ARGV[5], ARGV[6], ARGV[7], ARGV[8]
local lines, max_attempts, bl_after, lease_ms = cjson.decode(ARGV[9]), tonumber(ARGV[10]), tonumber(ARGV[11]), tonumber(ARGV[12])
local kind = ARGV[13]
local name = task_name(kind, n)
local jk, tk = jkey(jid), tkey(jid, kind)
if redis.call('HGET', tk, 'f:' .. n) ~= fence or redis.call('HGET', tk, 's:' .. n) ~= 'rendering' then
  if owns(sk, id, worker) and not active(redis.call('HGET', jk, 'state')) then drop_entry(sk, id) end
  return 'stale'
end
drop_entry(sk, id)
local attempts = tonumber(redis.call('HGET', tk, 'a:' .. n) or '1')
redis.call('HSET', tk, 'e:' .. n, err)
local tagged = {}
for _, line in ipairs(lines) do table.insert(tagged, '[' .. worker .. ' ' .. name .. '] ' .. line) end
table.insert(tagged, '[' .. worker .. ' ' .. name .. '] error: ' .. err)
log_lines(jid, tagged)
if redis.call('EXISTS', P .. ':worker:' .. worker) == 1 then
  redis.call('HINCRBY', P .. ':worker:' .. worker, 'tiles_failed', 1)
end
emit(jid, 'error', ev(kind, n, {worker = worker, attempt = attempts, message = err}))
local blocked = false
if redis.call('HINCRBY', jk .. ':workerfails', worker, 1) >= bl_after then
  if redis.call('SADD', jk .. ':blocklist', worker) == 1 then
    blocked = true
    emit(jid, 'blocklisted', {worker = worker})
  end
end
if attempts >= max_attempts then
  fail_task(jid, kind, n, name .. ' failed after ' .. attempts .. ' attempts: ' .. err)
  return 'failed'
end
if blocked then
  local anyone = false
  for _, w in ipairs(redis.call('ZRANGEBYSCORE', P .. ':workers', NOW - lease_ms, '+inf')) do
    if redis.call('SISMEMBER', jk .. ':blocklist', w) == 0 then anyone = true end
  end
  if not anyone then
    fail_job(jid, 'every live worker is blocklisted for this job; last error (' .. name .. '): ' .. err)
    return 'failed'
  end
end
enqueue(jid, kind, n, ensure_band(redis.call('HGET', jk, 'priority')))
ring()
emit(jid, kind, ev(kind, n, {state = 'queued', reason = 'retry', attempt = attempts}))
return 'requeued'
"""

_RELEASE = r"""
-- ARGV: P, worker, jid, n, fence, sk, id, kind
local worker, jid, n, fence, sk, id, kind = ARGV[2], ARGV[3], ARGV[4], ARGV[5], ARGV[6], ARGV[7], ARGV[8]
local jk, tk = jkey(jid), tkey(jid, kind)
if not owns(sk, id, worker) then return 'stale' end
-- The fence first: a newer claim holds this entry now, perhaps this same worker's own
-- takeover after its lease lapsed; dropping the entry would lose the task.
if redis.call('HGET', tk, 'f:' .. n) ~= fence then return 'stale' end
drop_entry(sk, id)
if not active(redis.call('HGET', jk, 'state')) then return 'dropped' end
if redis.call('HGET', tk, 's:' .. n) ~= 'rendering' then return 'stale' end
redis.call('HINCRBY', tk, 'a:' .. n, -1)
enqueue(jid, kind, n, ensure_band(redis.call('HGET', jk, 'priority')))
ring()
emit(jid, kind, ev(kind, n, {state = 'queued', reason = 'released', worker = worker}))
return 'requeued'
"""

_CANCEL = r"""
local jid = ARGV[2]
local state = redis.call('HGET', jkey(jid), 'state')
if not state then return 'missing' end
if not active(state) then return state end
set_state(jid, 'cancelled')
abandon(jid)
return 'ok'
"""

_RETRY = r"""
local jid = ARGV[2]
local jk = jkey(jid)
local state = redis.call('HGET', jk, 'state')
if not state then return {'missing', '0'} end
if state ~= 'failed' and state ~= 'cancelled' then return {state, '0'} end
redis.call('DEL', jk .. ':blocklist', jk .. ':workerfails')
redis.call('HDEL', jk, 'error')
set_state(jid, 'queued')
local sk = ensure_band(redis.call('HGET', jk, 'priority'))
local count = 0
for _, kind in ipairs(KINDS) do
  local tk = tkey(jid, kind)
  local waits = tonumber(redis.call('HGET', jk, 'deps:' .. kind) or '0')
  for n = 0, total_of(jid, kind) - 1 do
    if redis.call('HGET', tk, 's:' .. n) ~= 'done' then
      redis.call('HSET', tk, 'a:' .. n, 0)
      redis.call('HDEL', tk, 'e:' .. n)
      if waits > 0 then
        task_state(jid, kind, n, 'waiting')
      else
        enqueue(jid, kind, n, sk)
        count = count + 1
      end
    end
  end
end
ring()
emit(jid, 'retry', {tiles = count})
return {'ok', tostring(count)}
"""

_DELETE = r"""
local jid = ARGV[2]
local jk = jkey(jid)
local state = redis.call('HGET', jk, 'state')
if not state then return 'missing' end
if state == 'assembling' then return state end
local idem = redis.call('HGET', jk, 'idem_key')
if not idem then
  local token = redis.call('HGET', jk, 'client_token')  -- a job from before users
  if token then idem = P .. ':token:' .. token end
end
if idem and redis.call('GET', idem) == jid then redis.call('DEL', idem) end
purge(jid)
redis.call('ZREM', P .. ':jobs', jid)
redis.call('ZREM', P .. ':jobs:owner:' .. owner_of(redis.call('HGET', jk, 'owner')), jid)
redis.call('ZREM', P .. ':jobs:' .. state, jid)
redis.call('DEL', jk, tkey(jid, 'tile'), tkey(jid, 'photon'), jk .. ':events', jk .. ':log',
  jk .. ':workerfails', jk .. ':blocklist', jk .. ':finalize')
return 'ok'
"""

_RECOVER = r"""
-- ARGV: P, ttl_ms. Jobs left in assembling whose assembler's guard lapsed.
local out = {}
for _, jid in ipairs(redis.call('ZRANGE', P .. ':jobs:assembling', 0, -1)) do
  if redis.call('SET', jkey(jid) .. ':finalize', 'assembling', 'NX', 'PX', ARGV[2]) then table.insert(out, jid) end
end
return out
"""

_FINISH = r"""
-- ARGV: P, jid, render_seconds
local jid = ARGV[2]
local jk = jkey(jid)
if redis.call('HGET', jk, 'state') ~= 'assembling' then return 'no' end
redis.call('HSET', jk, 'render_seconds', ARGV[3])
redis.call('SET', jk .. ':finalize', 'done')
set_state(jid, 'done')
return 'ok'
"""

_REOPEN = r"""
-- ARGV: P, jid, tile... : tiles whose stored result was lost go back to the queue.
local jid = ARGV[2]
local jk = jkey(jid)
if redis.call('HGET', jk, 'state') ~= 'assembling' then return 'no' end
redis.call('DEL', jk .. ':finalize')
set_state(jid, 'running')
local sk = ensure_band(redis.call('HGET', jk, 'priority'))
for i = 3, #ARGV do
  redis.call('HSET', tkey(jid, 'tile'), 'a:' .. ARGV[i], 0)
  enqueue(jid, 'tile', ARGV[i], sk)
end
ring()
return 'ok'
"""

_ABORT = r"""
-- ARGV: P, jid, message: assembly failed for good.
local jid = ARGV[2]
if redis.call('HGET', jkey(jid), 'state') ~= 'assembling' then return 'no' end
redis.call('DEL', jkey(jid) .. ':finalize')
fail_job(jid, ARGV[3])
return 'ok'
"""

_HEARTBEAT = r"""
-- ARGV: P, worker, ttl_ms, prune_ms, field, value, ...
local worker, ttl, prune = ARGV[2], ARGV[3], tonumber(ARGV[4])
local wk = P .. ':worker:' .. worker
redis.call('ZADD', P .. ':workers', NOW, worker)
redis.call('HSETNX', wk, 'started_at', NOW)
redis.call('HSET', wk, 'last_seen', NOW)
for i = 5, #ARGV, 2 do
  if ARGV[i + 1] == '' then redis.call('HDEL', wk, ARGV[i]) else redis.call('HSET', wk, ARGV[i], ARGV[i + 1]) end
end
redis.call('PEXPIRE', wk, ttl)
for _, w in ipairs(redis.call('ZRANGEBYSCORE', P .. ':workers', '-inf', NOW - prune)) do
  redis.call('ZREM', P .. ':workers', w)
  redis.call('DEL', P .. ':worker:' .. w)
end
return NOW
"""

_NOW = "return NOW"


@dataclass(frozen=True)
class Task:
    """A claimed task: what a worker renders and the fence token it reports back with.

    ``kind`` is ``tile`` (``tile`` is the tile index) or ``photon`` (``tile`` is the
    photon task's index, pass * photon_tasks + chunk).
    """

    job: str
    tile: int
    fence: int
    attempt: int
    stream: str
    entry_id: str
    ticket: int
    kind: str = "tile"

    @property
    def name(self) -> str:
        return f"tile {self.tile}" if self.kind == "tile" else f"{self.kind} task {self.tile}"


TASK_KINDS = ("photon", "tile")  # the Lua's KINDS: prerequisites first


@dataclass(frozen=True)
class Stage:
    """One kind of task of a job at submit: ``tasks`` of them, ``after`` the kind they wait on.

    ``label`` is what the job's ``stage`` shows while these tasks run.
    """

    kind: str
    tasks: int
    label: str
    after: str | None = None

    def as_json(self) -> dict:
        d: dict[str, Any] = {"kind": self.kind, "tasks": int(self.tasks), "label": self.label}
        if self.after:
            d["after"] = self.after
        return d


class QueueUnavailable(RuntimeError):
    """Redis cannot be reached (the caller backs off and retries)."""


def _ms_to_s(v: Any) -> float | None:
    return None if v in (None, "") else int(float(v)) / 1000.0


class Queue:
    """The farm's Redis protocol. Thread-safe (redis-py pools connections)."""

    def __init__(
        self,
        client: redis.Redis,
        *,
        prefix: str = "clfarm",
        lease_seconds: float = 30.0,
        max_attempts: int = 3,
        blocklist_failures: int = 3,
    ):
        self.r = client
        self.prefix = prefix
        self.lease_ms = max(1, int(lease_seconds * 1000))
        self.max_attempts = max_attempts
        self.blocklist_failures = blocklist_failures
        s = lambda body: client.register_script(_PRELUDE + body)  # noqa: E731
        self._submit, self._claim, self._renew = s(_SUBMIT), s(_CLAIM), s(_RENEW)
        self._complete, self._fail, self._release = s(_COMPLETE), s(_FAIL), s(_RELEASE)
        self._cancel, self._retry, self._delete = s(_CANCEL), s(_RETRY), s(_DELETE)
        self._recover, self._finish, self._reopen = s(_RECOVER), s(_FINISH), s(_REOPEN)
        self._heartbeat, self._now, self._abort = s(_HEARTBEAT), s(_NOW), s(_ABORT)

    @classmethod
    def from_settings(cls, settings, client: redis.Redis | None = None) -> Queue:
        if client is None:
            if not settings.redis_url:
                raise QueueUnavailable("no Redis configured (set CLFARM_REDIS_URL)")
            client = connect(settings.redis_url)
        return cls(
            client,
            lease_seconds=settings.lease_seconds,
            max_attempts=settings.max_attempts,
            blocklist_failures=settings.blocklist_failures,
        )

    def _k(self, *parts: str) -> str:
        return ":".join((self.prefix,) + parts)

    # -- health -------------------------------------------------------------------------
    def ping(self) -> bool:
        return bool(self.r.ping())

    def now(self) -> float:
        """The Redis clock, seconds."""
        return int(self._now(args=[self.prefix])) / 1000.0

    # -- jobs ---------------------------------------------------------------------------
    def submit(
        self,
        job_id: str,
        *,
        priority: int,
        tiles: int | None = None,
        fields: dict[str, Any],
        client_token: str | None = None,
        stages: list[Stage] | None = None,
    ) -> tuple[str, bool]:
        """Create the job and enqueue its tasks; (job id, created). An existing client token returns its job.

        ``stages`` (prerequisites first) gives tasks of several kinds and their
        dependencies; the default is one stage of ``tiles`` tiles.
        """
        if stages is None:
            stages = [Stage("tile", int(tiles or 0), "tiles")]
        for st in stages:
            if st.kind not in TASK_KINDS:
                raise ValueError(f"unknown task kind {st.kind!r}")
        flat: list[Any] = []
        for k, v in fields.items():
            flat += [k, v]
        spec = json.dumps([st.as_json() for st in stages])
        status, jid = self._submit(args=[self.prefix, job_id, priority, spec, client_token or "", *flat])
        return jid, status == "created"

    def get_job(self, job_id: str, *, tiles: bool = True) -> Job | None:
        jk = self._k("job", job_id)
        p = self.r.pipeline(transaction=False)
        p.hgetall(jk)
        p.lrange(jk + ":log", -50, -1)
        p.smembers(jk + ":blocklist")
        if tiles:
            p.hgetall(jk + ":tiles")
            p.hgetall(jk + ":photons")
        out = p.execute()
        h = out[0]
        if not h:
            return None
        return self._job_from(h, out[1], sorted(out[2]), out[3] if tiles else None, out[4] if tiles else None)

    @staticmethod
    def _task_fields(hash_: dict, n: int) -> dict:
        g = lambda f: hash_.get(f"{f}:{n}")  # noqa: E731
        prog = g("p")
        frac = None
        if prog:
            done, _, tot = prog.partition("/")
            frac = int(done) / int(tot) if tot and int(tot) else None
        return dict(
            index=n,
            state=g("s") or TileState.queued,
            attempts=int(g("a") or 0),
            worker=g("w"),
            error=g("e"),
            seconds=float(g("sec")) if g("sec") else None,
            started_at=_ms_to_s(g("ts")),
            finished_at=_ms_to_s(g("te")),
            progress=frac,
        )

    def _job_from(self, h: dict, log: list[str], blocklist: list[str], tiles_hash: dict | None, photons_hash: dict | None = None) -> Job:
        total = int(h.get("tiles", 0))
        counts = TileCounts(total=total, **{s.value: max(0, int(h.get(f"n_{s.value}", 0))) for s in TileState})
        n_photon = int(h.get("photon_tasks", 0))
        photon_counts = None
        if n_photon:
            photon_counts = TileCounts(total=n_photon, **{s.value: max(0, int(h.get(f"photon_n_{s.value}", 0))) for s in TileState})
        tiles = photon_tasks = None
        if tiles_hash is not None:
            tiles = [TileInfo(**self._task_fields(tiles_hash, n)) for n in range(total)]
        if photons_hash is not None and n_photon:
            chunks = max(1, int(h.get("photon_chunks", 1)))
            photon_tasks = [
                PhotonTaskInfo(pass_index=n // chunks, chunk=n % chunks, **self._task_fields(photons_hash, n)) for n in range(n_photon)
            ]
        rs = h.get("render_seconds")
        return Job(
            id=h["id"],
            name=h.get("name", ""),
            state=h["state"],
            priority=int(h.get("priority", 0)),
            client_token=h.get("client_token"),
            owner=owner_name(h.get("owner")),
            scene_sha256=h.get("scene_sha256", ""),
            width=int(h.get("width", 0)),
            height=int(h.get("height", 0)),
            spp=int(h.get("spp", 0)),
            tile_size=int(h.get("tile_size", 0)),
            counts=counts,
            stage=h.get("stage") or None,
            photon_counts=photon_counts,
            created_at=_ms_to_s(h.get("created_at")) or 0.0,
            **{f"{s.value}_at": _ms_to_s(h.get(f"{s.value}_at")) for s in JobState},
            error=h.get("error"),
            log=log,
            blocklist=blocklist,
            render_seconds=float(rs) if rs else None,
            tiles=tiles,
            photon_tasks=photon_tasks,
        )

    def list_jobs(self, *, state: JobState | None = None, limit: int = 50, cursor: int | None = None, owner: str | None = None) -> JobList:
        """Newest first; ``cursor`` is the sequence number below which the next page starts.

        ``owner``: only that user's jobs, read from the user's own index (a page costs
        O(page), whatever the other users have); with a ``state`` too, the user's jobs are
        read newest first in batches and kept when in that state.
        """
        top = f"({cursor}" if cursor is not None else "+inf"
        rows: Any
        if owner is None:
            key = self._k("jobs", state.value) if state else self._k("jobs")
            rows = self.r.zrevrangebyscore(key, top, "-inf", start=0, num=limit + 1, withscores=True)
        else:
            rows = self._owner_rows(owner, state, top, limit + 1)
        page, more = rows[:limit], len(rows) > limit
        p = self.r.pipeline(transaction=False)
        for jid, _ in page:
            jk = self._k("job", jid)
            p.hgetall(jk)
            p.smembers(jk + ":blocklist")
        out = p.execute()
        jobs = [self._job_from(out[2 * i], [], sorted(out[2 * i + 1]), None) for i in range(len(page)) if out[2 * i]]
        return JobList(jobs=jobs, next_cursor=int(page[-1][1]) if more and page else None)

    def _owner_rows(self, owner: str, state: JobState | None, top: str, want: int) -> list[tuple[str, float]]:
        self.index_owners()
        key = self._k("jobs", "owner", owner)
        if state is None:
            return self.r.zrevrangebyscore(key, top, "-inf", start=0, num=want, withscores=True)  # type: ignore[return-value]
        out: list[tuple[str, float]] = []
        batch = max(64, 2 * want)
        while len(out) < want:
            rows: Any = self.r.zrevrangebyscore(key, top, "-inf", start=0, num=batch, withscores=True)
            if not rows:
                break
            p = self.r.pipeline(transaction=False)
            for jid, _ in rows:
                p.hget(self._k("job", jid), "state")
            out += [row for row, st in zip(rows, p.execute(), strict=True) if st == state.value]
            top = f"({int(rows[-1][1])}"
        return out[:want]

    def job_owner(self, job_id: str) -> str | None:
        """The user who owns the job, or None if there is no such job."""
        h: Any = self.r.hmget(self._k("job", job_id), ["id", "owner"])
        return owner_name(h[1]) if h[0] else None

    def job_owners(self, job_ids: list[str]) -> list[str | None]:
        p = self.r.pipeline(transaction=False)
        for jid in job_ids:
            p.hmget(self._k("job", jid), ["id", "owner"])
        return [owner_name(h[1]) if h[0] else None for h in p.execute()]

    def cancel(self, job_id: str) -> str:
        """'ok', 'missing', or the state that cannot be cancelled."""
        return self._cancel(args=[self.prefix, job_id])

    def retry(self, job_id: str) -> tuple[str, int]:
        """('ok', tiles requeued), or ('missing' | the state that cannot be retried, 0)."""
        status, n = self._retry(args=[self.prefix, job_id])
        return status, int(n)

    def delete(self, job_id: str) -> str:
        return self._delete(args=[self.prefix, job_id])

    # -- worker side ------------------------------------------------------------------------
    def claim(self, worker: str, scan: int = 64) -> tuple[Task | None, str]:
        """The highest-priority task (an expired one first), or (None, doorbell id to wait from)."""
        res = self._claim(args=[self.prefix, worker, self.lease_ms, self.max_attempts, scan])
        if res[0] == "":
            return None, res[1]
        sk, eid, jid, n, fence, attempts, ticket, kind = res
        return Task(jid, int(n), int(fence), int(attempts), sk, eid, int(ticket), kind), ""

    def wait_for_work(self, after: str, timeout: float) -> bool:
        """Block until the doorbell rings after ``after`` (or the timeout); True if it rang."""
        ms = int(max(0.001, min(timeout, MAX_BLOCK_SECONDS)) * 1000)
        return bool(self.r.xread({self._k("doorbell"): after or "$"}, count=1, block=ms))

    def renew(self, worker: str, task: Task, progress: str = "") -> str:
        """Extend the lease: 'ok', 'cancelled' (job no longer active) or 'lost' (taken over)."""
        return self._renew(args=[self.prefix, worker, task.job, task.tile, task.fence, task.stream, task.entry_id, progress, task.kind])

    def fail(self, worker: str, task: Task, error: str, log_lines: list[str]) -> str:
        """Report a failed tile: 'requeued', 'failed' (the job failed) or 'stale'."""
        return self._fail(
            args=[
                self.prefix,
                worker,
                task.job,
                task.tile,
                task.fence,
                task.stream,
                task.entry_id,
                error[:4000],
                json.dumps([line[:500] for line in log_lines[-40:]]),
                self.max_attempts,
                self.blocklist_failures,
                self.lease_ms,
                task.kind,
            ]
        )

    def release(self, worker: str, task: Task) -> str:
        """Give a task back unfinished (shutdown, cancel): 'requeued', 'dropped' or 'stale'."""
        return self._release(args=[self.prefix, worker, task.job, task.tile, task.fence, task.stream, task.entry_id, task.kind])

    def heartbeat(self, worker: str, info: dict[str, Any]) -> None:
        flat: list[Any] = []
        for k, v in info.items():
            flat += [k, "" if v is None else v]
        ttl = self.lease_ms * 10
        self._heartbeat(args=[self.prefix, worker, ttl, ttl, *flat])

    def deregister(self, worker: str) -> None:
        p = self.r.pipeline()
        p.zrem(self._k("workers"), worker)
        p.delete(self._k("worker", worker))
        p.execute()

    def workers(self) -> list[WorkerInfo]:
        now = self.now()
        rows = self.r.zrange(self._k("workers"), 0, -1, withscores=True)
        p = self.r.pipeline(transaction=False)
        for wid, _ in rows:
            p.hgetall(self._k("worker", wid))
        out = []
        for (wid, score), h in zip(rows, p.execute(), strict=False):
            last = score / 1000.0
            out.append(
                WorkerInfo(
                    id=wid,
                    host=h.get("host", ""),
                    pid=int(h["pid"]) if h.get("pid") else None,
                    device=h.get("device", ""),
                    compute_units=int(h["compute_units"]) if h.get("compute_units") else None,
                    alive=now - last < self.lease_ms / 1000.0,
                    last_seen=last,
                    started_at=_ms_to_s(h.get("started_at")),
                    job=h.get("job") or None,
                    tile=int(h["tile"]) if h.get("tile") else None,
                    photon_task=int(h["photon_task"]) if h.get("photon_task") else None,
                    tiles_done=int(h.get("tiles_done", 0)),
                    tiles_failed=int(h.get("tiles_failed", 0)),
                    scenes_built=int(h.get("scenes_built", 0)),
                )
            )
        return out

    # -- API side: results and assembly -----------------------------------------------------
    def tile_fence(self, job_id: str, tile: int, kind: str = "tile") -> tuple[str | None, int | None]:
        """(task state, current fence) — a cheap check before storing an upload."""
        s, f = self.r.hmget(self._k("job", job_id, f"{kind}s"), [f"s:{tile}", f"f:{tile}"])
        return s, int(f) if f else None

    def complete(self, job_id: str, tile: int, fence: int, worker: str, seconds: float, kind: str = "tile") -> tuple[str, int, int]:
        """Mark a stored task done and XACK it: ('ok' | 'finalize' | 'duplicate' | 'stale' | 'gone', done, total).

        done and total count the tasks of ``kind``. 'finalize' is returned to exactly
        one caller per job: it must assemble the frame. Completing the last task of a
        kind that others wait on enqueues those (in the same script).
        """
        res = self._complete(
            args=[self.prefix, job_id, tile, fence, worker, repr(float(seconds)), self.lease_ms, kind, *TILE_SECONDS_BUCKETS]
        )
        return res[0], int(res[1]) if len(res) > 1 else 0, int(res[2]) if len(res) > 2 else 0

    def task_states(self, job_id: str, kind: str, indices: list[int]) -> list[str | None]:
        """The states of tasks ``indices`` of ``kind`` (None: no such task)."""
        if not indices:
            return []
        return self.r.hmget(self._k("job", job_id, f"{kind}s"), [f"s:{n}" for n in indices])

    def done_tiles(self, job_id: str, total: int) -> list[int]:
        states = self.r.hmget(self._k("job", job_id, "tiles"), [f"s:{n}" for n in range(total)]) if total else []
        return [n for n, s in enumerate(states) if s == TileState.done.value]

    def extend_assembly(self, job_id: str) -> None:
        self.r.pexpire(self._k("job", job_id, "finalize"), self.lease_ms)

    def finish_assembly(self, job_id: str, render_seconds: float) -> bool:
        return self._finish(args=[self.prefix, job_id, repr(float(render_seconds))]) == "ok"

    def reopen_tiles(self, job_id: str, tiles: list[int]) -> bool:
        """Send tiles whose stored results are missing back to the queue (the job returns to running)."""
        return self._reopen(args=[self.prefix, job_id, *tiles]) == "ok"

    def abort_assembly(self, job_id: str, message: str) -> bool:
        return self._abort(args=[self.prefix, job_id, message[:4000]]) == "ok"

    def recover_assembly(self) -> list[str]:
        """Jobs whose assembler vanished; each is returned to exactly one caller."""
        return list(self._recover(args=[self.prefix, self.lease_ms]))

    # -- metrics ----------------------------------------------------------------------------
    def stats(self) -> dict[str, Any]:
        now_ms = int(self.now() * 1000)
        p = self.r.pipeline(transaction=False)
        for s in JobState:
            p.zcard(self._k("jobs", s.value))
        p.hgetall(self._k("stats"))
        p.zcount(self._k("workers"), now_ms - self.lease_ms, "+inf")
        p.zrange(self._k("bands"), 0, -1)
        out = p.execute()
        n = len(JobState)
        jobs = {s.value: out[i] for i, s in enumerate(JobState)}
        st, alive, bands = out[n], out[n + 1], out[n + 2]
        depth = 0
        for b in bands:
            sk = self._k("tasks", f"{int(b):03d}")
            try:
                depth += max(0, self.r.xlen(sk) - int(self.r.xpending(sk, GROUP)["pending"]))
            except redis.ResponseError:
                pass
        buckets = [(b, int(st.get(f"le:{b!r}", st.get(f"le:{b}", 0)))) for b in TILE_SECONDS_BUCKETS]
        return {
            "jobs": jobs,
            "tiles_rendered": int(st.get("tiles_rendered", 0)),
            "tile_seconds_sum": float(st.get("tile_seconds_sum", 0.0)),
            "tile_seconds_buckets": buckets,
            "workers_alive": int(alive),
            "queue_depth": depth,
        }

    # -- per-client accounting (the API's limit on queued jobs per client) -----------------
    def _script(self, name: str, body: str):
        script = getattr(self, name, None)
        if script is None:
            script = self.r.register_script(_PRELUDE + body)
            setattr(self, name, script)
        return script

    def active_jobs_of(self, owner: str) -> int:
        """Jobs of ``owner`` still queued or running (the others leave its set as they are counted)."""
        return int(self._script("_owned_count", _OWNED_COUNT)(args=[self.prefix, owner]))

    def own(self, job_id: str, owner: str | None = None) -> None:
        """Count the job against ``owner`` (None: the ``owner`` field it was submitted with; retry)."""
        self._script("_own", _OWN)(args=[self.prefix, job_id, owner or ""])

    # -- users (see service.users): per-user job index, asset uploaders, session key -------------
    _owners_indexed = False

    def index_owners(self, batch: int = 500) -> None:
        """Put the jobs from before users into the index of their user (default), once per farm."""
        if self._owners_indexed:
            return
        if self.r.get(self._k("owner-index")) != "1":
            after = 0  # by seq, not by rank: jobs submitted or deleted meanwhile move no other job's place
            while after >= 0:
                after = int(self._script("_index_owners", _INDEX_OWNERS)(args=[self.prefix, after, batch]))
            self.r.set(self._k("owner-index"), "1")
        self._owners_indexed = True

    def add_asset_owner(self, sha256: str, user: str) -> None:
        self.r.sadd(self._k("asset", sha256, "owners"), user)

    def asset_owned_by(self, sha256: str, user: str) -> bool:
        """Whether ``user`` uploaded the asset; an asset from before users (no uploader recorded) is default's."""
        key = self._k("asset", sha256, "owners")
        p = self.r.pipeline(transaction=False)
        p.sismember(key, user)
        p.exists(key)
        member, exists = p.execute()
        return bool(member) or (not exists and user == "default")

    def session_secret(self) -> bytes:
        """The farm's key for session cookies: made once (SET NX), the same for every API instance."""
        import secrets

        key = self._k("session-secret")
        self.r.set(key, secrets.token_hex(32), nx=True)
        return bytes.fromhex(str(self.r.get(key)))

    # -- the render cache (service.render_cache): a user's done job by its render key -------------
    # p:cache:<owner>:<key> -> job id, and p:cache-of:<job> -> "<owner> <key>" to clear it on delete.
    # Plain SET/GET/DEL: a lost race costs one cache miss or one stale entry that the reader checks.
    def cached_render(self, owner: str, key: str) -> str | None:
        """The job id recorded for ``owner``'s render ``key`` (the caller checks that it is still done)."""
        jid = self.r.get(self._k("cache", owner, key))
        return str(jid) if jid else None

    def remember_render(self, owner: str, key: str, job_id: str) -> None:
        p = self.r.pipeline(transaction=True)
        p.set(self._k("cache", owner, key), job_id)
        p.set(self._k("cache-of", job_id), f"{owner} {key}")
        p.execute()

    def forget_render(self, job_id: str, owner: str | None = None, key: str | None = None) -> None:
        """Drop the job's cache entry (its own, or the one named, if it still names this job)."""
        rev = self._k("cache-of", job_id)
        if owner is None or key is None:
            entry = self.r.get(rev)
            if not entry:
                return
            owner, _, key = str(entry).rpartition(" ")
        fwd = self._k("cache", owner, key)
        if self.r.get(fwd) == job_id:
            self.r.delete(fwd)
        self.r.delete(rev)


_OWNED_COUNT = r"""
local k = P .. ':owner:' .. ARGV[2]
local n = 0
for _, jid in ipairs(redis.call('SMEMBERS', k)) do
  if active(redis.call('HGET', jkey(jid), 'state')) then n = n + 1 else redis.call('SREM', k, jid) end
end
return n
"""

_INDEX_OWNERS = r"""
-- ARGV: P, after, count: index up to count jobs of p:jobs with seq > after under their user; the last seq, or -1.
local after, count = ARGV[2], tonumber(ARGV[3])
local rows = redis.call('ZRANGEBYSCORE', P .. ':jobs', '(' .. after, '+inf', 'WITHSCORES', 'LIMIT', 0, count)
for i = 1, #rows, 2 do
  redis.call('ZADD', P .. ':jobs:owner:' .. owner_of(redis.call('HGET', jkey(rows[i]), 'owner')), rows[i + 1], rows[i])
end
if #rows < 2 * count then return -1 end
return tonumber(rows[#rows])
"""

_OWN = r"""
local jid, owner = ARGV[2], ARGV[3]
if owner == '' then owner = redis.call('HGET', jkey(jid), 'owner') end
-- A job from before users counted against its token's digest; the token is the user default now.
if owner and string.sub(owner, 1, 6) == 'token:' then owner = 'default' end
if owner then redis.call('SADD', P .. ':owner:' .. owner, jid) end
return 1
"""


class AsyncEvents:
    """Reads a job's event stream without tying up a thread (the SSE endpoint)."""

    def __init__(self, client: aioredis.Redis, prefix: str = "clfarm"):
        self.r = client
        self.prefix = prefix

    async def job_state(self, job_id: str) -> str | None:
        return await self.r.hget(f"{self.prefix}:job:{job_id}", "state")

    async def read(self, job_id: str, after: str, block: float) -> list[tuple[str, str, dict]]:
        key = f"{self.prefix}:job:{job_id}:events"
        ms = int(max(0.001, min(block, MAX_BLOCK_SECONDS)) * 1000)
        res = await self.r.xread({key: after}, count=500, block=ms)
        return [(eid, f.get("type", ""), json.loads(f.get("data") or "{}")) for _, entries in res for eid, f in entries]

    async def last_id(self, job_id: str) -> str:
        last = await self.r.xrevrange(f"{self.prefix}:job:{job_id}:events", count=1)
        return last[0][0] if last else "0-0"
