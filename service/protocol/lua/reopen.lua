-- ARGV: P, jid, tile... : tiles whose stored result was lost go back to the queue.
local jid = ARGV[2]
local jk = jkey(jid)
if redis.call('HGET', jk, 'state') ~= 'assembling' then return 'no' end
redis.call('DEL', jk .. ':finalize')
set_state(jid, 'running')
local sk = ensure_band(redis.call('HGET', jk, 'priority'))
for i = 3, #ARGV do
  redis.call('HSET', tkey(jid, 'tile'), 'a:' .. ARGV[i], 0)
  enqueue(jid, 'tile', ARGV[i], sk)
end
ring()
return 'ok'
