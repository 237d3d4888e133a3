-- ARGV: P, jid, spp (the job's now), new spp, new scene sha256: a done job renders samples
-- [spp, new spp) of every tile again (service/protocol/refine.py).
local jid, old, new, sha = ARGV[2], ARGV[3], ARGV[4], ARGV[5]
if not (count_arg(old) and count_arg(new)) or tonumber(new) <= tonumber(old) then return {'invalid', '0'} end
local jk = jkey(jid)
local state = redis.call('HGET', jk, 'state')
if not state then return {'missing', '0'} end
if state ~= 'done' then return {state, '0'} end
if tonumber(redis.call('HGET', jk, 'spp') or '-1') ~= tonumber(old) then return {'changed', '0'} end  -- another refine came first
redis.call('HSET', jk, 'spp', new, 'first_sample', old, 'scene_sha256', sha)
redis.call('HINCRBY', jk, 'refines', 1)
redis.call('HDEL', jk, 'render_seconds', 'error')
redis.call('DEL', jk .. ':finalize')
set_state(jid, 'running')
local sk = ensure_band(redis.call('HGET', jk, 'priority'))
local tk = tkey(jid, 'tile')
local total = total_of(jid, 'tile')
for n = 0, total - 1 do
  redis.call('HSET', tk, 'a:' .. n, 0)
  redis.call('HDEL', tk, 'e:' .. n, 'te:' .. n, 'sec:' .. n, 'fw:' .. n)
  enqueue(jid, 'tile', n, sk)
end
redis.call('HSET', jk, 'stage', redis.call('HGET', jk, 'label:tile') or 'tiles')
ring()
emit(jid, 'refine', {spp = tonumber(new), first_sample = tonumber(old), tiles = total})
return {'ok', tostring(total)}
