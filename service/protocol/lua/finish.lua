-- ARGV: P, jid, render_seconds
local jid = ARGV[2]
local rs = tonumber(ARGV[3])
if not finite(rs) or rs < 0 then return 'invalid' end
local jk = jkey(jid)
if redis.call('HGET', jk, 'state') ~= 'assembling' then return 'no' end
redis.call('HSET', jk, 'render_seconds', ARGV[3])
redis.call('SET', jk .. ':finalize', 'done')
set_state(jid, 'done')
return 'ok'
