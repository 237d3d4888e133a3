-- ARGV: P, jid[, cutoff_ms]. With a cutoff (the retention sweep, service/api/job_retention.py), only a job that
-- ended (done, failed, cancelled) before it is deleted, else 'kept'. The job is gone at once for every reader (its hash, indexes and logs); the stream
-- entries of its tiles go now for a job of at most one clean-up chunk (chunk_of), else by
-- lua/cleanup.lua in chunks from P:deleted:<jid> (cursor, total) and its renamed tile hash
-- P:deleted:<jid>:tiles (the jobs of P:deleting; every API's recovery loop continues them).
local jid = ARGV[2]
local jk = jkey(jid)
local state = redis.call('HGET', jk, 'state')
if not state then return 'missing' end
if state == 'assembling' then return state end
if ARGV[3] then
  local ended = tonumber(redis.call('HGET', jk, state .. '_at') or '')
  if not (state == 'done' or state == 'failed' or state == 'cancelled') or not ended or ended >= tonumber(ARGV[3]) then
    return 'kept'
  end
end
local idem = redis.call('HGET', jk, 'idem_key')
if not idem then
  local token = redis.call('HGET', jk, 'client_token')  -- a job from before users
  if token then idem = P .. ':token:' .. token end
end
if idem and redis.call('GET', idem) == jid then redis.call('DEL', idem) end
stop_enqueue(jid)
redis.call('ZREM', P .. ':cleaning', jid)  -- its clean-up is the delete's now
redis.call('ZREM', P .. ':controlling', jid)
local ptk = tkey(jid, 'photon')
for n = 0, total_of(jid, 'photon') - 1 do purge_task(ptk, n) end
local tk, total, chunk = tkey(jid, 'tile'), total_of(jid, 'tile'), chunk_of(jid)
if total <= chunk then
  for n = 0, total - 1 do purge_task(tk, n) end
  redis.call('UNLINK', tk)
elseif redis.call('EXISTS', tk) == 1 then
  local dk = P .. ':deleted:' .. jid
  redis.call('UNLINK', dk .. ':tiles')  -- (an id is never reused; this only makes the rename safe)
  redis.call('RENAME', tk, dk .. ':tiles')
  redis.call('HSET', dk, 'cursor', 0, 'total', total, 'chunk', chunk)
  redis.call('ZADD', P .. ':deleting', NOW, jid)
end
redis.call('ZREM', P .. ':jobs', jid)
redis.call('ZREM', P .. ':jobs:owner:' .. owner_of(redis.call('HGET', jk, 'owner')), jid)
redis.call('ZREM', P .. ':jobs:' .. state, jid)
-- UNLINK: a big hash (a sequence's frames, its task logs) is freed off Redis's main thread
redis.call('UNLINK', jk, ptk, jk .. ':events', jk .. ':log', jk .. ':workerfails', jk .. ':blocklist',
  jk .. ':finalize', jk .. ':tasklogs', jk .. ':frames')
return 'ok'
