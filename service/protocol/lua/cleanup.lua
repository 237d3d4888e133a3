-- ARGV: P, jid, chunk. The next chunk of an ended job's per-task clean-up: {'more' | 'done', tasks left}.
-- A deleted job (P:deleted:<jid>, see delete.lua): its tiles' stream entries leave, then its renamed
-- tile hash goes. A cancelled or failed one (its field 'cleanup', see abandon_chunk): its tiles stop. An
-- active one whose priority or suspension changed (its field 'control', see control_chunk): its queued tiles follow.
local jid, chunk = ARGV[2], tonumber(ARGV[3])
if not (count_arg(chunk) and chunk >= 1) then return redis.error_reply('cleanup: chunk must be a whole number >= 1') end
local dk = P .. ':deleted:' .. jid
local d = redis.call('HMGET', dk, 'cursor', 'total')
if d[1] then
  local from, total = tonumber(d[1]), tonumber(d[2])
  local to = math.min(total, from + chunk)
  local tk = dk .. ':tiles'
  for n = from, to - 1 do purge_task(tk, n) end
  if to < total then
    redis.call('HSET', dk, 'cursor', to)
    return {'more', tostring(total - to)}
  end
  redis.call('UNLINK', dk, tk)  -- off the main thread
  redis.call('ZREM', P .. ':deleting', jid)
  return {'done', '0'}
end
redis.call('ZREM', P .. ':deleting', jid)
if redis.call('HEXISTS', jkey(jid), 'control') == 1 then  -- a priority or suspension change's pass (job_gates.lua)
  local _, _, rest = control_chunk(jid, chunk)
  return {rest > 0 and 'more' or 'done', tostring(rest)}
end
if not cleaning(jid) then
  redis.call('ZREM', P .. ':cleaning', jid)
  return {'done', '0'}
end
local left = abandon_chunk(jid, chunk)
return {left > 0 and 'more' or 'done', tostring(left)}
