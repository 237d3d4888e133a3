-- A batch upload's stored tasks completed in one call, each exactly as its own `complete` would
-- (in order, one after the other: its own fence and claimant checked, its own outcome and event),
-- so a stale one is refused alone and the rest complete.
-- ARGV: P, jid, worker, finalize_ttl_ms, kind, B, B bucket bounds, then n, fence, seconds per task.
-- Returns three values per task, in order: status, done, total ('0' where the status has no counts).
local jid, worker, ttl, kind, nb = ARGV[2], ARGV[3], ARGV[4], ARGV[5], tonumber(ARGV[6])
-- Every input first (Redis does not undo a script that fails half-way).
if not count_arg(ttl) then return {'invalid', 'finalize_ttl_ms: must be a count'} end
if not count_arg(nb) or 6 + nb > #ARGV or (#ARGV - 6 - nb) % 3 ~= 0 then
  return {'invalid', 'arguments: B bucket bounds, then (task, fence, seconds) triples'}
end
local bounds = {}
for i = 7, 6 + nb do
  if not finite(tonumber(ARGV[i])) then return {'invalid', 'bucket bounds: must be finite'} end
  bounds[#bounds + 1] = ARGV[i]
end
for i = 7 + nb, #ARGV, 3 do
  if not count_arg(ARGV[i]) then return {'invalid', 'task: must be a count'} end
  local s = tonumber(ARGV[i + 2])
  if not finite(s) or s < 0 then return {'invalid', 'seconds: must be a finite number >= 0'} end
end
touch(tonumber(ttl))
local out = {}
for i = 7 + nb, #ARGV, 3 do
  local res = complete_task(jid, kind, ARGV[i], ARGV[i + 1], worker, ARGV[i + 2], ttl, bounds)
  out[#out + 1] = res[1]
  out[#out + 1] = res[2] or '0'
  out[#out + 1] = res[3] or '0'
end
return out
