local k = P .. ':owner:' .. ARGV[2]
local n = 0
for _, jid in ipairs(redis.call('SMEMBERS', k)) do
  if active(redis.call('HGET', jkey(jid), 'state')) then n = n + 1 else redis.call('SREM', k, jid) end
end
return n
