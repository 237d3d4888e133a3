-- ARGV: P, worker, ttl_ms, prune_ms, lease_ms, field, value, ...
local worker, ttl, prune, lease_ms = ARGV[2], ARGV[3], tonumber(ARGV[4]), tonumber(ARGV[5])
if not (count_arg(ttl) and count_arg(prune) and count_arg(lease_ms)) then return redis.error_reply('heartbeat: bad numbers') end
if (#ARGV - 5) % 2 ~= 0 then return redis.error_reply('heartbeat: fields come in pairs') end
touch(lease_ms)
local wk = P .. ':worker:' .. worker
redis.call('ZADD', P .. ':workers', NOW, worker)
redis.call('HSETNX', wk, 'started_at', NOW)
redis.call('HSET', wk, 'last_seen', NOW)
for i = 6, #ARGV, 2 do
  if ARGV[i + 1] == '' then redis.call('HDEL', wk, ARGV[i]) else redis.call('HSET', wk, ARGV[i], ARGV[i + 1]) end
end
redis.call('PEXPIRE', wk, ttl)
for _, w in ipairs(redis.call('ZRANGEBYSCORE', P .. ':workers', '-inf', NOW - prune)) do
  redis.call('ZREM', P .. ':workers', w)
  redis.call('DEL', P .. ':worker:' .. w)
  redis.call('HDEL', P .. ':worker-control', w)
end
return NOW
