-- ARGV: P, cursor (a job seq: the sweep goes on after it; 0 at the start), count (jobs looked at, at most).
-- Active jobs whose task records Redis has lost (an eviction policy other than noeviction drops keys one by
-- one, or someone deleted a key):
-- * a kind of task with tasks but no hash of them. A claim fails such a job when it meets one of its stream
--   entries (claim.lua); with the stream evicted too nothing ever met one, and the job waited for ever. This
--   sweep (every API's recovery loop, a page of the active jobs a period) fails it, saying so; a retry renders
--   its tasks again.
-- * the task stream alone (its jobs' hashes kept): the entries of their queued tasks went with it, and the
--   claims of the tasks being rendered; nothing would ever hand those tasks out again (the job stayed at "n/m
--   tiles" for ever). A job is looked at when its priority's stream is gone, or was made again (P:streams) after
--   the job was queued or last looked at: each of its queued or rendering tasks whose entry is not in its stream
--   (not held, for one rendering) is enqueued again, a chunk of tiles a sweep (cursor 'relink'), and its holder's
--   attempt is not charged (the stream's loss is not its failure). Its holder's renewal then hears 'lost' and
--   its upload 'stale': the task is rendered once more, by whoever claims it.
-- Returns {next cursor (0: the sweep starts again), {failed job id, ...}, {job id, tasks enqueued again, ...}}.
local cursor, count = tonumber(ARGV[2]), tonumber(ARGV[3])
if not (count_arg(cursor) and count_arg(count) and count >= 1) then return redis.error_reply('lost_records: bad numbers') end

local function num(x) return tonumber(x or '') or 0 end

-- Whether the job's entries may have gone with its priority's stream (a pass of `relink_chunk` tells).
local function entries_at_risk(jid)
  local jk = jkey(jid)
  if is_suspended(jk) then return false end  -- its queued tasks have no entries (park); resume enqueues them
  local live = 0
  for _, kind in ipairs(KINDS) do
    live = live + num(redis.call('HGET', jk, cfield(kind, 'queued'))) + num(redis.call('HGET', jk, cfield(kind, 'rendering')))
  end
  if live == 0 then return false end
  local sk = band_key(redis.call('HGET', jk, 'priority') or '50')
  if not stream_exists(sk) then return true end
  -- (made in the same ms as the job was queued: looked at, since the two may be a DEL apart; a job whose own submit
  -- made the stream gets one pass that finds every entry there)
  local since = math.max(num(redis.call('HGET', jk, 'queued_at')), num(redis.call('HGET', jk, 'relinked_at')))
  return num(redis.call('HGET', P .. ':streams', sk)) >= since
end

-- Whether stream `sk` has entry `id` and it is this task's (a stream made again in the ms its old entries were added
-- in gives new entries their ids: an id alone does not tell).
local function has_entry(sk, id, jid, kind, n, ticket)
  if not stream_exists(sk) then return false end
  local e = redis.call('XRANGE', sk, id, id)[1]
  if not e then return false end
  local f = {}
  for i = 1, #e[2], 2 do f[e[2][i]] = e[2][i + 1] end
  return f['job'] == jid and (f['kind'] or 'tile') == kind and f['tile'] == tostring(n) and f['ticket'] == ticket
end

-- One task: enqueued again where its entry is gone. 1 if it was.
local function relink_task(jid, kind, tk, n, nsk)
  local s = redis.call('HGET', tk, 's:' .. n)
  if s ~= 'queued' and s ~= 'rendering' then return 0 end
  local id, sk = redis.call('HGET', tk, 'x:' .. n), redis.call('HGET', tk, 'xs:' .. n)
  if not (id and sk) then return 0 end  -- parked, or counted queued and not enqueued yet (enqueue_chunk)
  if s == 'rendering' then
    if pending(sk, id) then return 0 end
    redis.call('HINCRBY', tk, 'a:' .. n, -1)  -- (its claim counted an attempt; the stream's loss is no failure of it)
  elseif has_entry(sk, id, jid, kind, n, redis.call('HGET', tk, 't:' .. n)) then
    return 0
  end
  enqueue(jid, kind, n, nsk)
  emit(jid, kind, ev(kind, n, {state = 'queued', reason = 'entry lost'}))
  return 1
end

-- The next chunk of a job's pass (its photon tasks, few, with the first): tasks enqueued again.
local function relink_chunk(jid)
  local jk, tk = jkey(jid), tkey(jid, 'tile')
  local from = num(redis.call('HGET', jk, 'relink'))
  local nsk = ensure_band(redis.call('HGET', jk, 'priority') or '50')
  local again = 0
  if from == 0 then
    local ptk = tkey(jid, 'photon')
    for n = 0, total_of(jid, 'photon') - 1 do again = again + relink_task(jid, 'photon', ptk, n, nsk) end
  end
  local total = total_of(jid, 'tile')
  local to = math.min(total, from + chunk_of(jid))
  for n = from, to - 1 do again = again + relink_task(jid, 'tile', tk, n, nsk) end
  again = again + num(redis.call('HGET', jk, 'relinked'))
  if to >= total then
    -- Looked at up to the pass's start: a stream made again since then makes another pass (the pass's own remaking
    -- of it, in its first chunk's ms, does not).
    redis.call('HSET', jk, 'relinked_at', num(redis.call('HGET', jk, 'relink_at') or NOW) + 1)
    redis.call('HDEL', jk, 'relink', 'relink_at', 'relinked')
    if again > 0 then
      log_lines(jid, {again .. ' task(s) enqueued again: their queue entries were gone (Redis lost the task stream ' .. nsk
        .. ' or its consumer group: a key evicted or deleted? the farm needs maxmemory-policy noeviction)'})
      ring()
    end
    return again, true
  end
  redis.call('HSET', jk, 'relink', to, 'relinked', again)
  return 0, false
end

local jobs = {}
for _, state in ipairs({'queued', 'running'}) do
  local page = redis.call('ZRANGEBYSCORE', P .. ':jobs:' .. state, '(' .. cursor, '+inf', 'WITHSCORES', 'LIMIT', 0, count)
  for i = 1, #page, 2 do table.insert(jobs, {tonumber(page[i + 1]), page[i]}) end
end
table.sort(jobs, function(a, b) return a[1] < b[1] end)
local next_cursor, failed, requeued = '0', {}, {}
for i = 1, math.min(count, #jobs) do
  local seq, jid = jobs[i][1], jobs[i][2]
  if i == count then next_cursor = tostring(seq) end  -- a full page: more may follow
  local jk = jkey(jid)
  local lost = false
  if active(redis.call('HGET', jk, 'state')) then
    for _, kind in ipairs(KINDS) do
      if total_of(jid, kind) > 0 and redis.call('EXISTS', tkey(jid, kind)) == 0 then
        fail_job(jid, 'Redis has lost the records of the job\'s ' .. kind .. 's (a key evicted? the farm needs '
          .. 'maxmemory-policy noeviction): retry the job to render them again')
        table.insert(failed, jid)
        lost = true
        break
      end
    end
    if not lost and (redis.call('HEXISTS', jk, 'relink') == 1 or entries_at_risk(jid)) then
      if redis.call('HEXISTS', jk, 'relink') == 0 then redis.call('HSET', jk, 'relink', 0, 'relink_at', NOW) end
      local again, finished = relink_chunk(jid)
      if finished and again > 0 then
        table.insert(requeued, jid)
        table.insert(requeued, tostring(again))
      end
    end
  end
end
return {next_cursor, failed, requeued}
