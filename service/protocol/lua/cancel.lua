local jid = ARGV[2]
local state = redis.call('HGET', jkey(jid), 'state')
if not state then return 'missing' end
if not active(state) then return state end
set_state(jid, 'cancelled')
abandon(jid)
return 'ok'
