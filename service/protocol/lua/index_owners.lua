-- ARGV: P, after, count: index up to count jobs of p:jobs with seq > after under their user; the last seq, or -1.
local after, count = ARGV[2], tonumber(ARGV[3])
local rows = redis.call('ZRANGEBYSCORE', P .. ':jobs', '(' .. after, '+inf', 'WITHSCORES', 'LIMIT', 0, count)
for i = 1, #rows, 2 do
  redis.call('ZADD', P .. ':jobs:owner:' .. owner_of(redis.call('HGET', jkey(rows[i]), 'owner')), rows[i + 1], rows[i])
end
if #rows < 2 * count then return -1 end
return tonumber(rows[#rows])
