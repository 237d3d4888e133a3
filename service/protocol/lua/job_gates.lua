-- Prepended after prelude.lua to every script (see scripts.py): what stands between a
-- queued task and a worker besides its priority (see service/protocol/job_control.py).
-- A job's required tags ('require_tags', comma-separated) must all be among the worker's;
-- a suspended job ('suspended' = 1) hands out nothing; a worker's control mark
-- (p:worker-control, field = worker id) 'draining' or 'disabled' claims nothing.
local function tag_set(csv)
  local s = {}
  for t in string.gmatch(csv or '', '[^,]+') do s[t] = true end
  return s
end

-- Whether a worker with tag set `wtags` may render job `jk`'s tasks.
local function tags_fit(jk, wtags)
  for t in string.gmatch(redis.call('HGET', jk, 'require_tags') or '', '[^,]+') do
    if not wtags[t] then return false end
  end
  return true
end

local function is_suspended(jk) return redis.call('HGET', jk, 'suspended') == '1' end

-- A suspended job's task leaves the stream and stays queued without an entry (a
-- takeover's task, whose worker died, goes back to queued); resuming enqueues it again.
local function park(sk, id, jid, kind, n)
  drop_entry(sk, id)
  local tk = tkey(jid, kind)
  redis.call('HDEL', tk, 'x:' .. n, 'xs:' .. n)
  if redis.call('HGET', tk, 's:' .. n) == 'rendering' then
    task_state(jid, kind, n, 'queued')
    redis.call('HDEL', tk, 'w:' .. n, 'p:' .. n)
  end
end

local function worker_control(worker) return redis.call('HGET', P .. ':worker-control', worker) end

-- A job's queued tasks brought in line with its priority and suspension (lua/job_control.lua), one
-- task: a suspended job's undelivered entry leaves its stream (queued without an entry, as park
-- leaves it); an active one's goes to its priority's stream `nsk` if it is elsewhere (same ticket),
-- or is enqueued if it has none. Tasks a worker has read are left alone. (moved, enqueued).
local function control_task(jid, kind, tk, n, nsk, suspended)
  if redis.call('HGET', tk, 's:' .. n) ~= 'queued' then return 0, 0 end
  local id, sk = redis.call('HGET', tk, 'x:' .. n), redis.call('HGET', tk, 'xs:' .. n)
  if id and sk and pending(sk, id) then return 0, 0 end
  if suspended then
    if id and sk then redis.call('XDEL', sk, id) end
    redis.call('HDEL', tk, 'x:' .. n, 'xs:' .. n)
    return 0, 0
  end
  if id and sk then
    if sk == nsk then return 0, 0 end
    redis.call('XDEL', sk, id)
    local nid = redis.call('XADD', nsk, '*', 'job', jid, 'kind', kind, 'tile', n, 'ticket', redis.call('HGET', tk, 't:' .. n))
    redis.call('HSET', tk, 'x:' .. n, nid, 'xs:' .. n, nsk)
    return 1, 0
  end
  enqueue(jid, kind, n, nsk)
  return 0, 1
end

-- The next chunk of tiles of a job's control pass from its cursor 'control' (P:controlling lists the
-- jobs that have one; a job that ended drops it): (moved, enqueued, tiles left).
local function control_chunk(jid, chunk)
  local jk, tk = jkey(jid), tkey(jid, 'tile')
  local from = tonumber(redis.call('HGET', jk, 'control') or '')
  if not from then return 0, 0, 0 end
  local total = total_of(jid, 'tile')
  if not active(redis.call('HGET', jk, 'state')) then from = total end
  local to = math.min(total, from + chunk)
  local suspended = is_suspended(jk)
  local nsk = ensure_band(redis.call('HGET', jk, 'priority'))
  local moved, enq = 0, 0
  for n = from, to - 1 do
    local m, e = control_task(jid, 'tile', tk, n, nsk, suspended)
    moved, enq = moved + m, enq + e
  end
  cursor_to(jid, 'control', 'controlling', to, total)
  if enq + moved > 0 then ring() end
  return moved, enq, total - to
end

-- A control pass starts over from tile 0 (a change mid-pass restarts it): the photon tasks (few) and
-- the first chunk of tiles now. (moved, enqueued).
local function control_start(jid)
  local jk = jkey(jid)
  local nsk = ensure_band(redis.call('HGET', jk, 'priority'))
  local suspended = is_suspended(jk)
  local ptk = tkey(jid, 'photon')
  local moved, enq = 0, 0
  for n = 0, total_of(jid, 'photon') - 1 do
    local m, e = control_task(jid, 'photon', ptk, n, nsk, suspended)
    moved, enq = moved + m, enq + e
  end
  redis.call('HSET', jk, 'control', 0)
  redis.call('ZADD', P .. ':controlling', tonumber(redis.call('HGET', jk, 'seq') or '0'), jid)
  local m, e = control_chunk(jid, chunk_of(jid))
  return moved + m, enq + e
end
