-- ARGV: P, jid, priority ('' keeps it), suspended ('' keeps it, '1' suspends, '0' resumes).
-- Changes a queued or running job's priority and/or suspension in one step:
-- {'ok', tasks moved to the new priority's stream, tasks re-enqueued by a resume},
-- or {'missing'} / {state} (a job that has ended or is assembling).
local jid, pri, susp = ARGV[2], ARGV[3], ARGV[4]
if pri ~= '' then
  local v = tonumber(pri)
  if not (count_arg(v) and v <= 100) then return redis.error_reply('job_control: priority must be a whole number 0-100') end
end
if susp ~= '' and susp ~= '0' and susp ~= '1' then return redis.error_reply('job_control: suspended must be 0 or 1') end
local jk = jkey(jid)
local state = redis.call('HGET', jk, 'state')
if not state then return {'missing'} end
if not active(state) then return {state} end

-- Every queued task of the job whose entry no worker has read yet.
local function undelivered(fn)
  for _, kind in ipairs(KINDS) do
    local tk = tkey(jid, kind)
    for n = 0, total_of(jid, kind) - 1 do
      if redis.call('HGET', tk, 's:' .. n) == 'queued' then
        local id, sk = redis.call('HGET', tk, 'x:' .. n), redis.call('HGET', tk, 'xs:' .. n)
        local delivered = id and sk and #redis.call('XPENDING', sk, 'workers', id, id, 1) > 0
        if not delivered then fn(kind, tk, n, id, sk) end
      end
    end
  end
end

local moved, resumed = 0, 0
if pri ~= '' then
  local old = tonumber(redis.call('HGET', jk, 'priority') or '0')
  local new = tonumber(pri)
  if old ~= new then
    redis.call('HSET', jk, 'priority', new)
    local nsk = ensure_band(new)
    -- Queued entries move to the new level's stream (same ticket: still the current one);
    -- tasks in hand finish where they are, and any requeue uses the new priority.
    undelivered(function(kind, tk, n, id, sk)
      if id and sk and sk ~= nsk then
        redis.call('XDEL', sk, id)
        local nid = redis.call('XADD', nsk, '*', 'job', jid, 'kind', kind, 'tile', n, 'ticket', redis.call('HGET', tk, 't:' .. n))
        redis.call('HSET', tk, 'x:' .. n, nid, 'xs:' .. n, nsk)
        moved = moved + 1
      end
    end)
    emit(jid, 'priority', {priority = new, previous = old, moved = moved})
    ring()
  end
end
if susp == '1' and not is_suspended(jk) then
  redis.call('HSET', jk, 'suspended', '1', 'suspended_at', NOW)
  -- Queued tasks leave the streams now (the queue depth stays true); tasks in hand finish.
  undelivered(function(kind, tk, n, id, sk)
    if id and sk then redis.call('XDEL', sk, id) end
    redis.call('HDEL', tk, 'x:' .. n, 'xs:' .. n)
  end)
  emit(jid, 'suspended', {suspended = true})
elseif susp == '0' and is_suspended(jk) then
  redis.call('HDEL', jk, 'suspended', 'suspended_at')
  local sk = ensure_band(redis.call('HGET', jk, 'priority'))
  undelivered(function(kind, tk, n, id, xsk)
    if id and xsk then redis.call('XDEL', xsk, id) end
    enqueue(jid, kind, n, sk)
    resumed = resumed + 1
  end)
  emit(jid, 'suspended', {suspended = false, requeued = resumed})
  ring()
end
return {'ok', tostring(moved), tostring(resumed)}
