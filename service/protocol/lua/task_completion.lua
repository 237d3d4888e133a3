-- Completing one stored task: complete.lua for one, complete_batch.lua for a batch upload's tiles.
-- The caller has checked every input (numbers finite, counts whole) and stamped the clock (`touch`).
-- Returns {status} or {status, done, total}: 'ok', 'frame' (the last of its frame), 'finalize' (the
-- last of the job: to exactly one caller), 'duplicate' (this claim completed it already), 'stale'
-- (another claim's task now), 'gone' (the job is no longer rendering).
local function complete_task(jid, kind, n, fence, worker, seconds_raw, ttl, bounds)
  local seconds = tonumber(seconds_raw)
  local jk, tk = jkey(jid), tkey(jid, kind)
  local state = redis.call('HGET', jk, 'state')
  if not state then return {'gone'} end
  local ts, f, w = unpack(redis.call('HMGET', tk, 's:' .. n, 'f:' .. n, 'w:' .. n))
  -- Only the claimant, with its claim's fence, completes a task (also a done one: a
  -- duplicate delivery comes from the worker that completed it).
  if f ~= fence or w ~= worker then return {'stale'} end
  if ts == 'done' then return {'duplicate'} end
  if not active(state) then return {'gone'} end
  if ts ~= 'rendering' then return {'stale'} end
  local sk, id = redis.call('HGET', tk, 'xs:' .. n), redis.call('HGET', tk, 'x:' .. n)
  if sk and id then drop_entry(sk, id) end
  task_state(jid, kind, n, 'done')
  redis.call('HSET', tk, 'te:' .. n, NOW, 'sec:' .. n, seconds_raw, 'w:' .. n, worker)
  redis.call('HDEL', tk, 'x:' .. n, 'xs:' .. n, 'p:' .. n)
  if kind == 'tile' then
    if redis.call('EXISTS', P .. ':worker:' .. worker) == 1 then
      redis.call('HINCRBY', P .. ':worker:' .. worker, 'tiles_done', 1)
    end
    local st = P .. ':stats'
    redis.call('HINCRBY', st, 'tiles_rendered', 1)
    redis.call('HINCRBYFLOAT', st, 'tile_seconds_sum', seconds_raw)
    for _, b in ipairs(bounds) do
      if seconds <= tonumber(b) then redis.call('HINCRBY', st, 'le:' .. b, 1) end
    end
  end
  local done, total = tonumber(redis.call('HGET', jk, cfield(kind, 'done'))), total_of(jid, kind)
  emit(jid, kind, ev(kind, n, {state = 'done', worker = worker, seconds = seconds, done = done, total = total}))
  prerequisite_done(jid, kind, kind == 'photon' and photon_frame_done(jid, n))  -- (a sequence's frame opens alone)
  -- A sequence (service/protocol/frames.py): the completion that makes a frame's last tile done says so, once.
  local frame_status = frame_completed(jid, kind, tonumber(n))
  local finished = true
  for _, k in ipairs(KINDS) do
    if tonumber(redis.call('HGET', jk, cfield(k, 'done')) or '0') < total_of(jid, k) then finished = false end
  end
  if not finished then frame_resume(jid) end
  if finished and redis.call('SET', jk .. ':finalize', 'assembling', 'NX', 'PX', ttl) then
    set_state(jid, 'assembling')
    return {'finalize', tostring(done), tostring(total)}
  end
  return {frame_status or 'ok', tostring(done), tostring(total)}
end
