-- ARGV: P, jid, n, fence, worker, seconds, finalize_ttl_ms, kind, bucket bounds...
local jid, n, fence, worker, seconds, ttl, kind = ARGV[2], ARGV[3], ARGV[4], ARGV[5], tonumber(ARGV[6]), ARGV[7], ARGV[8]
-- Every number first: a NaN would otherwise fail HINCRBYFLOAT after the task was marked done.
if not finite(seconds) or seconds < 0 then return {'invalid', 'seconds: must be a finite number >= 0'} end
if not count_arg(ttl) then return {'invalid', 'finalize_ttl_ms: must be a count'} end
local bounds = {}
for i = 9, #ARGV do
  if not finite(tonumber(ARGV[i])) then return {'invalid', 'bucket bounds: must be finite'} end
  bounds[#bounds + 1] = ARGV[i]
end
touch(tonumber(ttl))
return complete_task(jid, kind, n, fence, worker, ARGV[6], ttl, bounds)
