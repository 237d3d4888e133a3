-- ARGV: P, cursor (a job seq: the sweep goes on after it; 0 at the start), count (jobs looked at, at most).
-- Active jobs whose task records Redis has lost (an eviction policy other than noeviction drops keys one by
-- one): a kind of task with tasks but no hash of them. A claim fails such a job when it meets one of its stream
-- entries (claim.lua); with the stream evicted too nothing ever met one, and the job waited for ever. This
-- sweep (every API's recovery loop, a page of the active jobs a period) fails it, saying so; a retry renders
-- its tasks again. Returns {next cursor (0: the sweep starts again), failed job id, ...}.
local cursor, count = tonumber(ARGV[2]), tonumber(ARGV[3])
if not (count_arg(cursor) and count_arg(count) and count >= 1) then return redis.error_reply('lost_records: bad numbers') end
local jobs = {}
for _, state in ipairs({'queued', 'running'}) do
  local page = redis.call('ZRANGEBYSCORE', P .. ':jobs:' .. state, '(' .. cursor, '+inf', 'WITHSCORES', 'LIMIT', 0, count)
  for i = 1, #page, 2 do table.insert(jobs, {tonumber(page[i + 1]), page[i]}) end
end
table.sort(jobs, function(a, b) return a[1] < b[1] end)
local out = {'0'}
for i = 1, math.min(count, #jobs) do
  local seq, jid = jobs[i][1], jobs[i][2]
  if i == count then out[1] = tostring(seq) end  -- a full page: more may follow
  if active(redis.call('HGET', jkey(jid), 'state')) then
    for _, kind in ipairs(KINDS) do
      if total_of(jid, kind) > 0 and redis.call('EXISTS', tkey(jid, kind)) == 0 then
        fail_job(jid, 'Redis has lost the records of the job\'s ' .. kind .. 's (a key evicted? the farm needs '
          .. 'maxmemory-policy noeviction): retry the job to render them again')
        table.insert(out, jid)
        break
      end
    end
  end
end
return out
