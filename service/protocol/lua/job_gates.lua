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
