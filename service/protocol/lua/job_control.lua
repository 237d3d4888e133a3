-- ARGV: P, jid, priority ('' keeps it), suspended ('' keeps it, '1' suspends, '0' resumes).
-- Changes a queued or running job's priority and/or suspension in one step:
-- {'ok', tasks moved to the new priority's stream, tasks re-enqueued by a resume},
-- or {'missing'} / {state} (a job that has ended or is assembling).
-- The change itself is made here (claims park a suspended job's entries from now on); the queued
-- tasks are brought in line with it by control_chunk (job_gates.lua): its photon tasks and first
-- chunk of tiles here, the rest by lua/cleanup.lua (P:controlling), so for a job bigger than one
-- chunk the counts returned are those of the first chunk.
local jid, pri, susp = ARGV[2], ARGV[3], ARGV[4]
if pri ~= '' then
  local v = tonumber(pri)
  if not (count_arg(v) and v <= 100) then return redis.error_reply('job_control: priority must be a whole number 0-100') end
end
if susp ~= '' and susp ~= '0' and susp ~= '1' then return redis.error_reply('job_control: suspended must be 0 or 1') end
local jk = jkey(jid)
local state = redis.call('HGET', jk, 'state')
if not state then return {'missing'} end
if not active(state) then return {state} end

local changed, old_pri = false, nil
if pri ~= '' then
  old_pri = tonumber(redis.call('HGET', jk, 'priority') or '0')
  if old_pri ~= tonumber(pri) then
    redis.call('HSET', jk, 'priority', tonumber(pri))
    changed = true
  else
    old_pri = nil
  end
end
local suspending, resuming = false, false
if susp == '1' and not is_suspended(jk) then
  redis.call('HSET', jk, 'suspended', '1', 'suspended_at', NOW)
  suspending, changed = true, true
elseif susp == '0' and is_suspended(jk) then
  redis.call('HDEL', jk, 'suspended', 'suspended_at')
  resuming, changed = true, true
end
if not changed then return {'ok', '0', '0'} end
local moved, resumed = control_start(jid)
if old_pri then
  emit(jid, 'priority', {priority = tonumber(pri), previous = old_pri, moved = moved})
  ring()
end
if suspending then emit(jid, 'suspended', {suspended = true}) end
if resuming then
  emit(jid, 'suspended', {suspended = false, requeued = resumed})
  ring()
end
return {'ok', tostring(moved), tostring(resumed)}
