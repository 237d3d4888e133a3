-- ARGV: P, worker, jid, n, fence, sk, id, error, lines_json, max_attempts, blocklist_after, lease_ms, kind
local worker, jid, n, fence, sk, id, err = ARGV[2], ARGV[3], ARGV[4], ARGV[5], ARGV[6], ARGV[7], ARGV[8]
local lines, max_attempts, bl_after, lease_ms = cjson.decode(ARGV[9]), tonumber(ARGV[10]), tonumber(ARGV[11]), tonumber(ARGV[12])
local kind = ARGV[13]
if not (count_arg(max_attempts) and count_arg(bl_after) and count_arg(lease_ms)) then return redis.error_reply('fail: bad numbers') end
if type(lines) ~= 'table' then return redis.error_reply('fail: log lines must be a list') end
for _, line in ipairs(lines) do
  if type(line) ~= 'string' then return redis.error_reply('fail: log lines must be strings') end
end
touch(lease_ms)
local name = task_name(kind, n)
local jk, tk = jkey(jid), tkey(jid, kind)
local f, s, w = unpack(redis.call('HMGET', tk, 'f:' .. n, 's:' .. n, 'w:' .. n))
if f ~= fence or s ~= 'rendering' or w ~= worker then
  if owns(sk, id, worker) and not active(redis.call('HGET', jk, 'state')) then drop_entry(sk, id) end
  return 'stale'
end
drop_entry(sk, id)
redis.call('HINCRBY', P .. ':stats', 'failures:' .. kind, 1)  -- farm_metrics
local attempts = tonumber(redis.call('HGET', tk, 'a:' .. n) or '1')
redis.call('HSET', tk, 'e:' .. n, err)
-- fw: the one worker every failure of this task was on ('*' once it failed on two).
local only_on = redis.call('HGET', tk, 'fw:' .. n)
if only_on == false or only_on == worker then only_on = worker else only_on = '*' end
redis.call('HSET', tk, 'fw:' .. n, only_on)
local tagged = {}
for _, line in ipairs(lines) do table.insert(tagged, '[' .. worker .. ' ' .. name .. '] ' .. line) end
table.insert(tagged, '[' .. worker .. ' ' .. name .. '] error: ' .. err)
log_lines(jid, tagged)
if redis.call('EXISTS', P .. ':worker:' .. worker) == 1 then
  redis.call('HINCRBY', P .. ':worker:' .. worker, 'tiles_failed', 1)
end
emit(jid, 'error', ev(kind, n, {worker = worker, attempt = attempts, message = err}))
local blocked = false
if redis.call('HINCRBY', jk .. ':workerfails', worker, 1) >= bl_after then
  if redis.call('SADD', jk .. ':blocklist', worker) == 1 then
    blocked = true
    emit(jid, 'blocklisted', {worker = worker})
  end
end
-- Whether a live worker not blocklisted for the job is left to take the task.
local function anyone_left()
  for _, w in ipairs(redis.call('ZRANGEBYSCORE', P .. ':workers', NOW - lease_ms, '+inf')) do
    if redis.call('SISMEMBER', jk .. ':blocklist', w) == 0 then return true end
  end
  return false
end
-- A task that failed only on the worker this failure blocklists is charged to the worker, not to
-- the task: while another worker is left, it goes to that one even with its attempts spent. (A
-- faulty worker whose healthy peer holds every other tile of the job, a claimed batch of them,
-- takes the one tile it failed again and again: that tile has not failed anywhere else.)
if attempts >= max_attempts and not (blocked and only_on == worker and anyone_left()) then
  fail_task(jid, kind, n, name .. ' failed after ' .. attempts .. ' attempts: ' .. err)
  return 'failed'
end
if blocked and not anyone_left() then
  -- The task whose failure ends the job failed (it keeps its own error).
  task_state(jid, kind, n, 'failed')
  redis.call('HSET', tk, 'te:' .. n, NOW)
  fail_job(jid, 'every live worker is blocklisted for this job; last error (' .. name .. '): ' .. err)
  return 'failed'
end
enqueue(jid, kind, n, ensure_band(redis.call('HGET', jk, 'priority')))
ring()
redis.call('HINCRBY', P .. ':stats', 'retries:' .. kind, 1)  -- farm_metrics
emit(jid, kind, ev(kind, n, {state = 'queued', reason = 'retry', attempt = attempts}))
return 'requeued'
