-- ARGV: P, jid, n, fence, worker, seconds, finalize_ttl_ms, kind, bucket bounds...
local jid, n, fence, worker, seconds, ttl, kind = ARGV[2], ARGV[3], ARGV[4], ARGV[5], tonumber(ARGV[6]), ARGV[7], ARGV[8]
-- Every number first: a NaN would otherwise fail HINCRBYFLOAT after the task was marked done.
if not finite(seconds) or seconds < 0 then return {'invalid', 'seconds: must be a finite number >= 0'} end
if not count_arg(ttl) then return {'invalid', 'finalize_ttl_ms: must be a count'} end
for i = 9, #ARGV do
  if not finite(tonumber(ARGV[i])) then return {'invalid', 'bucket bounds: must be finite'} end
end
touch(tonumber(ttl))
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
