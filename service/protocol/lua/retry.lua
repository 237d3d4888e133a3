-- ARGV: P, jid, chunk (tiles enqueued now; see enqueue_chunk), ttl_ms (the assembly guard's, for a job
-- whose every task is done: it failed at its assembly, and assembles again: {'finalize', '0'}).
local jid, chunk, ttl = ARGV[2], tonumber(ARGV[3]), ARGV[4]
if not (count_arg(chunk) and chunk >= 1) then return redis.error_reply('retry: chunk must be a whole number >= 1') end
if not count_arg(ttl) then return redis.error_reply('retry: bad ttl') end
local jk = jkey(jid)
local state = redis.call('HGET', jk, 'state')
if not state then return {'missing', '0'} end
if state ~= 'failed' and state ~= 'cancelled' then return {state, '0'} end
if cleaning(jid) then return {'cleaning', '0'} end  -- Queue.retry finishes the clean-up (lua/cleanup.lua) first
redis.call('HSET', jk, 'chunk', chunk)
redis.call('DEL', jk .. ':blocklist', jk .. ':workerfails')
redis.call('HDEL', jk, 'error')
set_state(jid, 'queued')
local sk = ensure_band(redis.call('HGET', jk, 'priority'))
local count = 0
for _, kind in ipairs(KINDS) do
  local tk = tkey(jid, kind)
  local waits = tonumber(redis.call('HGET', jk, 'deps:' .. kind) or '0')
  local chunked = kind == 'tile' and waits == 0 and not redis.call('HGET', jk, 'after:tile')
  if chunked then  -- the unfinished tiles, the first chunk now and the rest by lua/enqueue.lua
    count = count + total_of(jid, kind) - tonumber(redis.call('HGET', jk, cfield(kind, 'done')) or '0')
    start_enqueue(jid, chunk)
  end
  for n = 0, chunked and -1 or total_of(jid, kind) - 1 do
    if redis.call('HGET', tk, 's:' .. n) ~= 'done' then
      redis.call('HSET', tk, 'a:' .. n, 0)
      redis.call('HDEL', tk, 'e:' .. n, 'fw:' .. n)
      if task_waits(jid, kind, n, waits) then  -- (a photon sequence's tile: its frame's photons)
        task_state(jid, kind, n, 'waiting')
      else
        enqueue(jid, kind, n, sk)
        count = count + 1
      end
    end
  end
end
-- A photon sequence: the open frames' tiles go before the photons still to trace (as open_frame has it).
if photon_gate_of(jid) > 0 then photons_behind(jid, 0) end
-- Nothing left to render (the frame failed to assemble: a full disk, say): the job assembles again, as
-- the completion of its last task had it do (lua/task_completion.lua); it stayed queued for ever before.
local finished = true
for _, k in ipairs(KINDS) do
  if tonumber(redis.call('HGET', jk, cfield(k, 'done')) or '0') < total_of(jid, k) then finished = false end
end
if finished then
  stop_enqueue(jid)
  emit(jid, 'retry', {tiles = 0})
  set_state(jid, 'assembling')
  if redis.call('SET', jk .. ':finalize', 'assembling', 'NX', 'PX', ttl) then return {'finalize', '0'} end
  return {'ok', '0'}  -- (a guard left: recover_assembly hands the job on when it lapses)
end
ring()
emit(jid, 'retry', {tiles = count})
return {'ok', tostring(count)}
