-- ARGV: P, worker, lease_ms, max_attempts, scan, fence, other fence, held ("stream entry,stream entry,..."),
-- the worker's tags ("a,b"), more (up to this many more tiles, see below; absent: 0), more_job (the job they may be of)
local worker, lease_ms, max_attempts, scan = ARGV[2], tonumber(ARGV[3]), tonumber(ARGV[4]), tonumber(ARGV[5])
local fence_a, fence_b = ARGV[6], ARGV[7]
local more, more_job = tonumber(ARGV[10] or '0'), ARGV[11] or ''
if not (count_arg(lease_ms) and count_arg(max_attempts) and count_arg(scan) and count_arg(more) and more <= 64) then return redis.error_reply('claim: bad numbers') end
if fence_a == fence_b or fence_a == '' or fence_b == '' then return redis.error_reply('claim: two distinct fences are needed') end
local held = {}
for item in string.gmatch(ARGV[8] or '', '[^,]+') do held[item] = true end
touch(lease_ms)
local blocked = {}
local wtags = tag_set(ARGV[9])
-- A draining or disabled worker gets nothing (third field: why).
local control = worker_control(worker)
if control == 'draining' or control == 'disabled' then
  local last = redis.call('XREVRANGE', P .. ':doorbell', '+', '-', 'COUNT', 1)
  return {'', last[1] and last[1][1] or '0-0', control}
end

local function adopt(sk, e, takeover)
  local id, arr = e[1], e[2]
  local f = {}
  for i = 1, #arr, 2 do f[arr[i]] = arr[i + 1] end
  local jid, kind, n, ticket = f['job'], f['kind'] or 'tile', f['tile'], f['ticket']
  if not (jid and n and ticket) then  -- not an entry of ours
    drop_entry(sk, id)
    return nil
  end
  local jk, tk = jkey(jid), tkey(jid, kind)
  local state = redis.call('HGET', jk, 'state')
  local ts = redis.call('HGET', tk, 's:' .. n)
  local prev = redis.call('HGET', tk, 'w:' .. n)
  -- This worker's own entry (a task it still holds: uploading, or rendered and waiting),
  -- whose lease lapsed while it was busy: XAUTOCLAIM has just reset its idle time, which
  -- is a renew. Not a takeover, not an attempt; the claim goes on to other work.
  if takeover and prev == worker and held[sk .. ' ' .. id] then return nil end
  -- An entry of an active job whose task records are gone (its enqueue wrote them): Redis lost the key (an
  -- eviction policy other than noeviction, a partial restore). The entry was dropped as stale and the job
  -- waited for ever; it fails, saying so (a retry renders its tasks again).
  if active(state) and redis.call('EXISTS', tk) == 0 then
    drop_entry(sk, id)
    fail_job(jid, task_name(kind, n) .. ': Redis has lost the records of the job\'s ' .. kind .. 's (a key evicted? '
      .. 'the farm needs maxmemory-policy noeviction): retry the job to render them again')
    return nil
  end
  if not active(state) or redis.call('HGET', tk, 't:' .. n) ~= ticket or ts == 'done' or ts == 'failed' then
    drop_entry(sk, id)
    return nil
  end
  if redis.call('SISMEMBER', jk .. ':blocklist', worker) == 1 then
    table.insert(blocked, {sk, id, arr, jid, n, kind})
    return nil
  end
  if is_suspended(jk) then
    park(sk, id, jid, kind, n)
    return nil
  end
  -- A job this worker lacks the tags for goes back behind the others, as for a blocklist.
  if not tags_fit(jk, wtags) then
    table.insert(blocked, {sk, id, arr, jid, n, kind})
    return nil
  end
  -- An entry read anew ('>') of a task already rendering: its group was made again (ensure_group) and its claim went
  -- with the old one; the holder hears 'lost' at its next renewal. Not charged again.
  local attempts = (not takeover and ts == 'rendering') and tonumber(redis.call('HGET', tk, 'a:' .. n) or '1')
    or redis.call('HINCRBY', tk, 'a:' .. n, 1)
  if takeover then
    redis.call('HINCRBY', P .. ':stats', 'takeovers:' .. kind, 1)  -- farm_metrics
    emit(jid, 'takeover', ev(kind, n, {worker = worker, previous = prev or cjson.null, attempt = attempts}))
    log_lines(jid, {task_name(kind, n) .. ': worker ' .. (prev or '?') .. ' stopped renewing its lease; taken over by ' .. worker})
    if attempts > max_attempts then
      drop_entry(sk, id)
      fail_task(jid, kind, n, task_name(kind, n) .. ': its worker stopped renewing the lease on each of ' .. (attempts - 1) ..
        ' attempts (last: ' .. (prev or '?') .. ')')
      return nil
    end
  end
  -- The fence is random (the caller's), so no one can guess another worker's; of the
  -- two offered, the one that differs from the last claim's.
  local fence = fence_a
  if redis.call('HGET', tk, 'f:' .. n) == fence then fence = fence_b end
  task_state(jid, kind, n, 'rendering')
  redis.call('HSET', tk, 'f:' .. n, fence, 'w:' .. n, worker, 'ts:' .. n, NOW, 'x:' .. n, id, 'xs:' .. n, sk)
  redis.call('HDEL', tk, 'p:' .. n)
  if state == 'queued' then set_state(jid, 'running') end
  emit(jid, kind, ev(kind, n, {state = 'rendering', worker = worker, attempt = attempts}))
  -- The job's sample range too (its current round: service/refine.py), read with the claim:
  -- the worker needs it for every tile, and this saves it a round trip per tile.
  local range = redis.call('HMGET', jk, 'first_sample', 'spp')
  return {sk, id, jid, n, fence, tostring(attempts), ticket, kind, range[1] or '0', range[2] or ''}
end

local result = nil
-- In the grace after an outage of the queue, nothing is taken over (see touch).
local takeovers = in_grace() and 0 or scan
local function claim_in(sk)
  for i = 1, takeovers do
    local ac = redis.call('XAUTOCLAIM', sk, 'workers', worker, lease_ms, '0-0', 'COUNT', 1)
    if #ac[2] == 0 or not ac[2][1] then break end
    local claimed = adopt(sk, ac[2][1], true)
    if claimed then return claimed end
  end
  for i = 1, scan do
    local rd = redis.call('XREADGROUP', 'GROUP', 'workers', worker, 'COUNT', 1, 'STREAMS', sk, '>')
    if not rd then break end
    local claimed = adopt(sk, rd[1][2][1], false)
    if claimed then return claimed end
  end
  return nil
end
for _, b in ipairs(redis.call('ZREVRANGE', P .. ':bands', 0, -1)) do
  local sk = band_key(b)
  -- A band whose stream Redis evicted has nothing to claim (its jobs' tasks went with it: lua/lost_records.lua
  -- enqueues them again); the next enqueue at its priority makes it again (ensure_band). One whose group is gone
  -- gets it again (ensure_group).
  if ensure_group(sk) then result = claim_in(sk) end
  if result then break end
  if not stream_exists(sk) or redis.call('XLEN', sk) == 0 then redis.call('ZREM', P .. ':bands', b) end
end
-- More tiles at once (a worker's small, fast tiles: one claim's round trip and script for several): the entries
-- that follow the one just claimed in its stream, while they are tiles of the job `more_job` (the one whose tile
-- time the worker sized `more` from) and, in a sequence, of the same frame (a frame's renderer is made by one
-- worker). Each is claimed as the first was (its own fence, lease and attempt): nothing is taken over here, and
-- an entry of anything else stays in the stream for the next claim (peeked at, not read).
if result and more > 0 and result[3] == more_job and result[8] == 'tile' then
  local sk, jid = result[1], result[3]
  local ft = frame_tiles_of(jid)
  local frame = ft > 0 and math.floor(tonumber(result[4]) / ft) or 0
  local function last_delivered()
    for _, g in ipairs(redis.call('XINFO', 'GROUPS', sk)) do
      local f = {}
      for i = 1, #g, 2 do f[g[i]] = g[i + 1] end
      if f['name'] == 'workers' then return f['last-delivered-id'] end
    end
    return nil
  end
  local taken, peeks = 0, 0
  while taken < more and peeks < more + scan do
    peeks = peeks + 1
    local last = last_delivered()
    if not last then break end
    local next_entry = redis.call('XRANGE', sk, '(' .. last, '+', 'COUNT', 1)[1]
    if not next_entry then break end
    local f = {}
    for i = 1, #next_entry[2], 2 do f[next_entry[2][i]] = next_entry[2][i + 1] end
    local n = tonumber(f['tile'] or '')
    if f['job'] ~= jid or (f['kind'] or 'tile') ~= 'tile' or not n or (ft > 0 and math.floor(n / ft) ~= frame) then break end
    local rd = redis.call('XREADGROUP', 'GROUP', 'workers', worker, 'COUNT', 1, 'STREAMS', sk, '>')
    if not rd then break end
    local extra = adopt(sk, rd[1][2][1], false)  -- nil: a stale entry, dropped (the next one is looked at)
    if extra then
      for _, v in ipairs(extra) do table.insert(result, v) end
      taken = taken + 1
    end
  end
end
-- Tasks of jobs this worker is blocklisted for go back, behind the others.
for _, bl in ipairs(blocked) do
  drop_entry(bl[1], bl[2])
  redis.call('HSET', tkey(bl[4], bl[6]), 'x:' .. bl[5], redis.call('XADD', bl[1], '*', unpack(bl[3])))
end
if result then return result end
local last = redis.call('XREVRANGE', P .. ':doorbell', '+', '-', 'COUNT', 1)
return {'', last[1] and last[1][1] or '0-0'}
