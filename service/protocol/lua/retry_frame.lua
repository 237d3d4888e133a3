-- ARGV: P, jid, frame index. Render one frame of a sequence again: its unfinished tiles, or every
-- tile when the frame is done. A failed or cancelled job returns to that state once the frame is
-- through (frame_resume); a done job is done again when it is.
local jid, i = ARGV[2], tonumber(ARGV[3])
if not count_arg(i) then return redis.error_reply('retry_frame: bad frame index') end
local jk = jkey(jid)
local state = redis.call('HGET', jk, 'state')
if not state then return {'missing', '0'} end
if state ~= 'failed' and state ~= 'cancelled' and state ~= 'done' then return {state, '0'} end
if cleaning(jid) then return {'cleaning', '0'} end  -- Queue.retry_frame finishes the clean-up first
local ft = frame_tiles_of(jid)
if ft <= 0 then return {'still', '0'} end
if i >= tonumber(redis.call('HGET', jk, 'frames') or '1') then return {'no_frame', '0'} end
local whole = frame_tasks_done(jid, i, ft)
redis.call('DEL', jk .. ':blocklist', jk .. ':workerfails', jk .. ':finalize')
if state == 'done' then redis.call('HDEL', jk, 'resume_state') else redis.call('HSET', jk, 'resume_state', state) end
if redis.call('HDEL', jk .. ':frames', 'a:' .. i) == 1 then redis.call('HINCRBY', jk, 'frames_done', -1) end
redis.call('HDEL', jk .. ':frames', 'c:' .. i)
set_state(jid, 'queued')
local sk = ensure_band(redis.call('HGET', jk, 'priority'))
local tk = tkey(jid, 'tile')
local count = 0
-- A photon sequence's frame: its unfinished photon tasks go again, and its tiles wait for them (photon_frames.lua).
local g, ptk = photon_gate_of(jid), tkey(jid, 'photon')
for n = i * g, i * g + g - 1 do
  if redis.call('HGET', ptk, 's:' .. n) ~= 'done' then
    redis.call('HSET', ptk, 'a:' .. n, 0)
    redis.call('HDEL', ptk, 'e:' .. n, 'fw:' .. n)
    enqueue(jid, 'photon', n, sk)
  end
end
for m = i * ft, i * ft + ft - 1 do
  if whole or redis.call('HGET', tk, 's:' .. m) ~= 'done' then
    redis.call('HSET', tk, 'a:' .. m, 0)
    redis.call('HDEL', tk, 'e:' .. m, 'fw:' .. m)
    if g > 0 and task_waits(jid, 'tile', m, 0) then task_state(jid, 'tile', m, 'waiting') else enqueue(jid, 'tile', m, sk) end
    count = count + 1
  end
end
ring()
emit(jid, 'retry', {tiles = count, frame = frame_number(jid, i), index = i})
emit(jid, 'frame', {index = i, frame = frame_number(jid, i), state = 'queued'})
return {'ok', tostring(count)}
