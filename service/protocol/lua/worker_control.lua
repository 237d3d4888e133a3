-- ARGV: P, worker, action, lease_ms. Actions:
--   drain    finish the task in hand, then claim nothing (the worker exits once its hands are empty)
--   disable  claim nothing until enabled (the worker gives back the task in hand and idles)
--   enable   undo either
--   drained  the worker itself, exiting after a drain: the mark goes with it
--   remove   forget an offline worker (its registry entry, its mark, its empty consumers)
-- Returns 'ok', 'missing' (no such worker) or 'alive' (remove: it heartbeats still).
local worker, action, lease_ms = ARGV[2], ARGV[3], tonumber(ARGV[4])
if not count_arg(lease_ms) then return redis.error_reply('worker_control: bad lease') end
local ck = P .. ':worker-control'
local seen = redis.call('ZSCORE', P .. ':workers', worker)
if action == 'drained' then
  if redis.call('HGET', ck, worker) == 'draining' then redis.call('HDEL', ck, worker) end
  return 'ok'
end
if not seen and redis.call('HEXISTS', ck, worker) == 0 then return 'missing' end
if action == 'drain' or action == 'disable' then
  if not seen then return 'missing' end
  redis.call('HSET', ck, worker, action == 'drain' and 'draining' or 'disabled')
  ring()  -- an idle worker wakes, claims, and hears it
  return 'ok'
elseif action == 'enable' then
  redis.call('HDEL', ck, worker)
  ring()
  return 'ok'
elseif action == 'remove' then
  if seen and tonumber(seen) >= NOW - lease_ms then return 'alive' end
  redis.call('ZREM', P .. ':workers', worker)
  redis.call('DEL', P .. ':worker:' .. worker)
  redis.call('HDEL', ck, worker)
  -- Its consumer goes from each task stream unless it still holds entries (they are
  -- taken over by the others' claims; deleting the consumer would lose them).
  for _, b in ipairs(redis.call('ZRANGE', P .. ':bands', 0, -1)) do
    local sk = band_key(b)
    local held = stream_exists(sk) and redis.pcall('XPENDING', sk, 'workers', '-', '+', 1, worker)
    if held and not held.err and #held == 0 then
      redis.pcall('XGROUP', 'DELCONSUMER', sk, 'workers', worker)
    end
  end
  return 'ok'
end
return redis.error_reply('worker_control: unknown action ' .. tostring(action))
