-- ARGV: P, jid, frame index: the frame's image and preview are written (the API's assembler, once per frame).
local jid, i = ARGV[2], tonumber(ARGV[3])
if not count_arg(i) then return redis.error_reply('frame_done: bad frame index') end
local jk = jkey(jid)
if not redis.call('HGET', jk, 'state') then return 'gone' end
if redis.call('HEXISTS', jk .. ':frames', 'c:' .. i) == 0 then return 'no' end  -- retried meanwhile
if redis.call('HSETNX', jk .. ':frames', 'a:' .. i, NOW) == 0 then return 'duplicate' end
local done = redis.call('HINCRBY', jk, 'frames_done', 1)
emit(jid, 'frame', {index = i, frame = frame_number(jid, i), state = 'done', done = done,
  total = tonumber(redis.call('HGET', jk, 'frames') or '1')})
return 'ok'
