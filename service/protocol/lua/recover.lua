-- ARGV: P, ttl_ms. Jobs left in assembling whose assembler's guard lapsed.
if not count_arg(ARGV[2]) then return redis.error_reply('recover: bad ttl') end
touch(tonumber(ARGV[2]))
local out = {}
for _, jid in ipairs(redis.call('ZRANGE', P .. ':jobs:assembling', 0, -1)) do
  if redis.call('SET', jkey(jid) .. ':finalize', 'assembling', 'NX', 'PX', ARGV[2]) then table.insert(out, jid) end
end
return out
