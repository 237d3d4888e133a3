-- ARGV: P, jid, chunk. The next chunk of a job's tiles not yet enqueued (see enqueue_chunk in the prelude):
-- {'more' | 'done', tiles enqueued now, tiles left to look at}; {'gone'} (no such job: it leaves P:enqueuing),
-- {'done'} (nothing left), {'suspended'} (nothing while the job is suspended: its tiles wait for the resume).
local jid, chunk = ARGV[2], tonumber(ARGV[3])
if not (count_arg(chunk) and chunk >= 1) then return redis.error_reply('enqueue: chunk must be a whole number >= 1') end
local jk = jkey(jid)
local state = redis.call('HGET', jk, 'state')
if not state then
  redis.call('ZREM', P .. ':enqueuing', jid)
  return {'gone', '0', '0'}
end
if not redis.call('HGET', jk, 'enqueued') or not active(state) then
  stop_enqueue(jid)  -- a job that ended has stopped already (abandon); this only tidies
  return {'done', '0', '0'}
end
if is_suspended(jk) then return {'suspended', '0', '0'} end
local count, left = enqueue_chunk(jid, chunk)
return {left > 0 and 'more' or 'done', tostring(count), tostring(left)}
