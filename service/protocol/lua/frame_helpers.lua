-- Sequences (service/protocol/frames.py), prepended after the prelude. Tile task n of a job with
-- 'frame_tiles' = T > 0 is tile n % T of frame index n // T (scene frame frame_start + index * frame_step);
-- the job's :frames hash keeps c:<index> (its last tile done) and a:<index> (its image written).
local function frame_tiles_of(jid) return tonumber(redis.call('HGET', jkey(jid), 'frame_tiles') or '0') end
local function frame_number(jid, i)
  local jk = jkey(jid)
  return tonumber(redis.call('HGET', jk, 'frame_start') or '1') + i * tonumber(redis.call('HGET', jk, 'frame_step') or '1')
end
local function frame_tasks_done(jid, i, ft)
  local tk = tkey(jid, 'tile')
  for m = i * ft, i * ft + ft - 1 do
    if redis.call('HGET', tk, 's:' .. m) ~= 'done' then return false end
  end
  return true
end

-- Task n of `kind` was just marked done: 'frame' if that made its frame's tiles all done (once per frame).
local function frame_completed(jid, kind, n)
  local ft = frame_tiles_of(jid)
  if kind ~= 'tile' or ft <= 0 then return nil end
  local i = math.floor(n / ft)
  if not frame_tasks_done(jid, i, ft) then return nil end
  if redis.call('HSETNX', jkey(jid) .. ':frames', 'c:' .. i, NOW) == 0 then return nil end
  emit(jid, 'frame', {index = i, frame = frame_number(jid, i), state = 'assembling'})
  return 'frame'
end

-- After `retry --frame` of a failed or cancelled job: once that frame's tiles are through while
-- others stay unfinished, the job returns to the state it was retried from.
local function frame_resume(jid)
  local jk = jkey(jid)
  local back = redis.call('HGET', jk, 'resume_state')
  if not back then return end
  for _, f in ipairs({'n_queued', 'n_rendering', 'n_waiting', 'photon_n_queued', 'photon_n_rendering'}) do
    if tonumber(redis.call('HGET', jk, f) or '0') > 0 then return end  -- (a photon frame's tiles wait on its photons)
  end
  redis.call('HDEL', jk, 'resume_state')
  set_state(jid, back)
end
