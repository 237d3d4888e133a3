-- ARGV: P, worker, jid, n, fence, sk, id, kind, lease_ms
local worker, jid, n, fence, sk, id, kind = ARGV[2], ARGV[3], ARGV[4], ARGV[5], ARGV[6], ARGV[7], ARGV[8]
local lease_ms = tonumber(ARGV[9])
if not count_arg(lease_ms) then return redis.error_reply('release: bad lease') end
touch(lease_ms)
local jk, tk = jkey(jid), tkey(jid, kind)
if not owns(sk, id, worker) then return 'stale' end
-- The fence first: a newer claim holds this entry now, perhaps this same worker's own
-- takeover after its lease lapsed; dropping the entry would lose the task.
local f, w = unpack(redis.call('HMGET', tk, 'f:' .. n, 'w:' .. n))
if f ~= fence or w ~= worker then return 'stale' end
drop_entry(sk, id)
if not active(redis.call('HGET', jk, 'state')) then return 'dropped' end
if redis.call('HGET', tk, 's:' .. n) ~= 'rendering' then return 'stale' end
redis.call('HINCRBY', tk, 'a:' .. n, -1)
enqueue(jid, kind, n, ensure_band(redis.call('HGET', jk, 'priority')))
ring()
emit(jid, kind, ev(kind, n, {state = 'queued', reason = 'released', worker = worker}))
return 'requeued'
