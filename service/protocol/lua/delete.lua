local jid = ARGV[2]
local jk = jkey(jid)
local state = redis.call('HGET', jk, 'state')
if not state then return 'missing' end
if state == 'assembling' then return state end
local idem = redis.call('HGET', jk, 'idem_key')
if not idem then
  local token = redis.call('HGET', jk, 'client_token')  -- a job from before users
  if token then idem = P .. ':token:' .. token end
end
if idem and redis.call('GET', idem) == jid then redis.call('DEL', idem) end
stop_enqueue(jid)
purge(jid)
redis.call('ZREM', P .. ':jobs', jid)
redis.call('ZREM', P .. ':jobs:owner:' .. owner_of(redis.call('HGET', jk, 'owner')), jid)
redis.call('ZREM', P .. ':jobs:' .. state, jid)
redis.call('DEL', jk, tkey(jid, 'tile'), tkey(jid, 'photon'), jk .. ':events', jk .. ':log',
  jk .. ':workerfails', jk .. ':blocklist', jk .. ':finalize', jk .. ':tasklogs', jk .. ':frames')
return 'ok'
