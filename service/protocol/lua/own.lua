local jid, owner = ARGV[2], ARGV[3]
if owner == '' then owner = redis.call('HGET', jkey(jid), 'owner') end
-- A job from before users counted against its token's digest; the token is the user default now.
if owner and string.sub(owner, 1, 6) == 'token:' then owner = 'default' end
if owner then redis.call('SADD', P .. ':owner:' .. owner, jid) end
return 1
