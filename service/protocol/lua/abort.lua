-- ARGV: P, jid, message: assembly failed for good.
local jid = ARGV[2]
if redis.call('HGET', jkey(jid), 'state') ~= 'assembling' then return 'no' end
redis.call('DEL', jkey(jid) .. ':finalize')
fail_job(jid, ARGV[3])
return 'ok'
