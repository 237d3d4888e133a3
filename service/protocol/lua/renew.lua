-- ARGV: P, worker, jid, n, fence, sk, id, progress, kind, lease_ms
local worker, jid, n, fence, sk, id, progress = ARGV[2], ARGV[3], ARGV[4], ARGV[5], ARGV[6], ARGV[7], ARGV[8]
local lease_ms = tonumber(ARGV[10])
if not count_arg(lease_ms) then return redis.error_reply('renew: bad lease') end
touch(lease_ms)
local tk = tkey(jid, ARGV[9])
local f, s, w = unpack(redis.call('HMGET', tk, 'f:' .. n, 's:' .. n, 'w:' .. n))
if f ~= fence or w ~= worker then
  -- No record of the job at all: Redis lost its data (restarted without AOF, FLUSHALL) or the job was deleted.
  if not f and redis.call('EXISTS', jkey(jid)) == 0 then return 'gone' end
  return 'lost'
end
-- This claim's own upload completed it (its entry is gone): nothing to renew, nothing lost.
if s == 'done' then return 'done' end
if not owns(sk, id, worker) then return 'lost' end
redis.call('XCLAIM', sk, 'workers', worker, 0, id, 'JUSTID')
if progress ~= '' then
  local old = redis.call('HGET', tk, 'p:' .. n)
  redis.call('HSET', tk, 'p:' .. n, progress)
  -- 'prep:STEP/STEPS:PHASE' while the worker prepares the scene (the job's `preparing` stage),
  -- 'DONE/TOTAL' samples per pixel once it renders.
  local step, steps, phase = string.match(progress, '^prep:(%d+)/(%d+):(%w+)$')
  if step then
    if old ~= progress then
      redis.call('HSETNX', jkey(jid), 'preparing_at', NOW)
      emit(jid, 'preparing', ev(ARGV[9], n, {worker = worker, step = tonumber(step), steps = tonumber(steps), phase = phase}))
    end
  else
    redis.call('HSETNX', jkey(jid), 'sampling_at', NOW)
  end
end
if not active(redis.call('HGET', jkey(jid), 'state')) then return 'cancelled' end
return 'ok'
