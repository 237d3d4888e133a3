-- Prepended to every script by service/protocol/scripts.py. Every script gets the key prefix as ARGV[1];
-- NOW is the Redis clock in ms, read once. Shared helpers follow.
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
  -- Made now (not there: the first job of this priority, or the stream evicted or deleted): its birth is kept, so
  -- that the sweep can tell the jobs whose entries were in the stream that went (lua/lost_records.lua).
  local made = redis.pcall('XGROUP', 'CREATE', sk, 'workers', '0', 'MKSTREAM')
  if type(made) == 'table' and made.ok then redis.call('HSET', P .. ':streams', sk, NOW) end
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

-- A chunked pass's cursor (the job's field, its job in P:<set> while the pass lasts) moved on to task `to` of
-- `total`: at the end the field and the listing go.
local function cursor_to(jid, field, set, to, total)
  if to >= total then
    redis.call('HDEL', jkey(jid), field)
    redis.call('ZREM', P .. ':' .. set, jid)
  else
    redis.call('HSET', jkey(jid), field, to)
  end
end

-- A job's tiles are enqueued in chunks (lua/enqueue.lua, service/protocol/enqueueing.py): the job's field
-- 'enqueued' is the next tile index not yet looked at, and P:enqueuing lists the jobs that have one. A tile
-- from there on is counted queued but has no state yet ('s:' absent) or, after a retry, is cancelled or
-- failed. One chunk enqueues those of [enqueued, enqueued + chunk) in index order (frame order) and moves
-- the field on in the same script, so a caller killed between chunks loses nothing and repeats nothing.
local function enqueue_chunk(jid, chunk)
  local jk, tk = jkey(jid), tkey(jid, 'tile')
  local from = tonumber(redis.call('HGET', jk, 'enqueued') or '')
  if not from then return 0, 0 end
  local total = total_of(jid, 'tile')
  local to = math.min(total, from + chunk)
  local sk = ensure_band(redis.call('HGET', jk, 'priority'))
  local count = 0
  for n = from, to - 1 do
    local s = redis.call('HGET', tk, 's:' .. n)
    if not s then
      redis.call('HSET', tk, 's:' .. n, 'queued')  -- counted queued already
    elseif s == 'cancelled' or s == 'failed' then
      redis.call('HSET', tk, 'a:' .. n, 0)
      redis.call('HDEL', tk, 'e:' .. n, 'fw:' .. n)  -- (as retry.lua: a retried tile's failures start again)
    end
    if not s or s == 'cancelled' or s == 'failed' then
      enqueue(jid, 'tile', n, sk)
      count = count + 1
    end
  end
  cursor_to(jid, 'enqueued', 'enqueuing', to, total)
  if count > 0 then ring() end
  return count, total - to
end

-- The tiles [0, total) of a job without prerequisites go to the chunked enqueue, the first chunk now.
local function start_enqueue(jid, chunk)
  redis.call('HSET', jkey(jid), 'enqueued', 0)
  redis.call('ZADD', P .. ':enqueuing', tonumber(redis.call('HGET', jkey(jid), 'seq')), jid)
  return enqueue_chunk(jid, chunk)
end

-- The job stops enqueueing (cancelled, failed, deleted).
local function stop_enqueue(jid)
  redis.call('HDEL', jkey(jid), 'enqueued')
  redis.call('ZREM', P .. ':enqueuing', jid)
end

local function drop_entry(sk, id)
  redis.call('XACK', sk, 'workers', id)
  redis.call('XDEL', sk, id)
end

-- A stream Redis lost (an eviction policy other than noeviction) holds nothing, and its group is gone with it:
-- XPENDING on it is a NOGROUP error, which failed every script that looked (a worker's claim took it down).
local function stream_exists(sk) return redis.call('EXISTS', sk) == 1 end

-- A stream whose consumer group is gone (an XGROUP DESTROY by hand) gets it again, from its first entry: the entries
-- are delivered again (a claim drops the stale ones), and the tasks held under the old group are enqueued again by
-- the sweep (lua/lost_records.lua: the stream's birth is now). Before, every claim met NOGROUP: a script error that
-- took the workers down. Whether the stream exists.
local function ensure_group(sk)
  if not stream_exists(sk) then return false end
  local made = redis.pcall('XGROUP', 'CREATE', sk, 'workers', '0')
  if type(made) == 'table' and made.ok then redis.call('HSET', P .. ':streams', sk, NOW) end
  return true
end

-- The pending entry `id` of stream `sk` ({id, consumer, idle, deliveries}), or nil: none, or no stream or group.
local function pending_entry(sk, id)
  if not stream_exists(sk) then return nil end
  local p = redis.pcall('XPENDING', sk, 'workers', id, id, 1)
  if p.err then return nil end  -- NOGROUP: the group is gone, and what it held with it
  return p[1]
end

-- Whether a worker has read entry `id` of stream `sk` and not acknowledged it.
local function pending(sk, id) return pending_entry(sk, id) ~= nil end

local function owns(sk, id, worker)
  local p = pending_entry(sk, id)
  return p ~= nil and p[2] == worker
end

-- A task's entry leaves its stream unless a worker holds it (a held one is dropped by its
-- worker's release, or at takeover, since its job is over).
local function purge_task(tk, n)
  local id, sk = redis.call('HGET', tk, 'x:' .. n), redis.call('HGET', tk, 'xs:' .. n)
  if id and sk and not pending(sk, id) then redis.call('XDEL', sk, id) end
end

-- Tasks a clean-up chunk visits at most: the job's enqueue chunk (submit.lua keeps it), 5000 for older jobs.
local function chunk_of(jid) return tonumber(redis.call('HGET', jkey(jid), 'chunk') or '') or 5000 end

-- A task neither done nor failed (waiting ones too) stops: the job has ended without it. One that
-- waits in the queue for its retry after a failed attempt (it has an error) is failed; the others
-- (never started, or cut short mid-attempt) are cancelled.
local function abandon_task(jid, kind, tk, n)
  purge_task(tk, n)
  local s = redis.call('HGET', tk, 's:' .. n)
  if not s then  -- never enqueued (counted queued): see enqueue_chunk
    s = 'queued'
    redis.call('HSET', tk, 's:' .. n, s)
  end
  if s == 'queued' and redis.call('HEXISTS', tk, 'e:' .. n) == 1 then
    task_state(jid, kind, n, 'failed')
  elseif s ~= 'done' and s ~= 'failed' then
    task_state(jid, kind, n, 'cancelled')
  end
end

-- A job that ended (cancelled, failed) has its tiles cleaned up in chunks (docs/big-jobs.md): the
-- job's field 'cleanup' is the next tile index to visit and P:cleaning lists the jobs that have one;
-- a chunk visits [cleanup, cleanup + chunk) and moves the field on in the same script (lua/cleanup.lua,
-- continued by every API's recovery loop). The job's state changed before the first chunk, so claims
-- drop its entries from then on (claim.lua: not active) and uploads are refused. Tiles left to visit.
local function abandon_chunk(jid, chunk)
  local jk, tk = jkey(jid), tkey(jid, 'tile')
  local from = tonumber(redis.call('HGET', jk, 'cleanup') or '')
  if not from then return 0 end
  local total = total_of(jid, 'tile')
  local to = math.min(total, from + chunk)
  for n = from, to - 1 do abandon_task(jid, 'tile', tk, n) end
  cursor_to(jid, 'cleanup', 'cleaning', to, total)
  return total - to
end

-- The job has ended without its unfinished tasks: nothing more is enqueued, its photon tasks (few)
-- stop now, its tiles from the first chunk on (the rest by lua/cleanup.lua).
local function abandon(jid)
  stop_enqueue(jid)
  redis.call('HDEL', jkey(jid), 'control')  -- a priority or suspension pass (job_gates.lua) has no more to do
  redis.call('ZREM', P .. ':controlling', jid)
  local ptk = tkey(jid, 'photon')
  for n = 0, total_of(jid, 'photon') - 1 do abandon_task(jid, 'photon', ptk, n) end
  redis.call('HSET', jkey(jid), 'cleanup', 0)
  redis.call('ZADD', P .. ':cleaning', tonumber(redis.call('HGET', jkey(jid), 'seq') or '0'), jid)
  abandon_chunk(jid, chunk_of(jid))
end

-- Whether the job's clean-up (abandon_chunk) has tiles left: a retry waits for its end (Queue.retry).
local function cleaning(jid) return redis.call('HEXISTS', jkey(jid), 'cleanup') == 1 end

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

-- A task of `kind` is done (once per task): the kinds after it count it off. `gated`: its frame's gate
-- opens the tiles it unblocks (photon sequences: lua/photon_frames.lua), the count is only kept; at 0
-- the kind opens all the same if tasks still wait (a job whose frames were not counted: one submitted
-- before the per-frame gate, its first photon tasks done before it).
local function prerequisite_done(jid, kind, gated)
  local jk = jkey(jid)
  for _, d in ipairs(KINDS) do
    if redis.call('HGET', jk, 'after:' .. d) == kind and redis.call('HINCRBY', jk, 'deps:' .. d, -1) == 0
        and (not gated or tonumber(redis.call('HGET', jk, cfield(d, 'waiting')) or '0') > 0) then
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

-- Inputs are checked before the first write: Redis does not roll a script back, so a
-- script that fails half-way (HINCRBYFLOAT of a NaN, say) would leave half its writes.
local function finite(x) return type(x) == 'number' and x == x and x > -math.huge and x < math.huge end
local function count_arg(x) local v = tonumber(x); return finite(v) and v >= 0 and v == math.floor(v) end

-- The queue's own heartbeat. Every script that workers run (claim, renew, heartbeat,
-- complete, fail, release) and the APIs' periodic recovery stamp p:clock's `seen`; in a
-- farm some worker heartbeats every lease/4 at most. A silence of more than half a lease
-- after which workers had been alive is an outage of the queue itself (Redis frozen,
-- restarted, or cut off from everyone): every lease ran on while no one could renew, so
-- takeovers wait one lease from the end of the silence (`grace_until`), in which every
-- live worker renews. (A farm whose only worker died and that nothing else talked to looks
-- the same: its tile is then taken over one lease later; nothing is lost.)
local function touch(lease_ms)
  local ck = P .. ':clock'
  local last = tonumber(redis.call('HGET', ck, 'seen') or '')
  if last and NOW - last > lease_ms / 2
      and #redis.call('ZRANGEBYSCORE', P .. ':workers', last - lease_ms, '+inf', 'LIMIT', 0, 1) > 0 then
    redis.call('HSET', ck, 'grace_until', NOW + lease_ms, 'outage_ms', NOW - last, 'outage_at', NOW)
    redis.call('HINCRBY', ck, 'outages', 1)
  end
  if not last or NOW > last then redis.call('HSET', ck, 'seen', NOW) end
end

local function in_grace() return NOW < tonumber(redis.call('HGET', P .. ':clock', 'grace_until') or '0') end
