-- A photon-mapping sequence's per-frame gate (prepended after frame_helpers.lua; docs/photon-mapping.md).
-- Its photon tasks are frame-major (service/protocol/photons.py: frame i's are [i*G, i*G + G), G = passes x
-- photon_chunks), and frame i's gather tiles need only frame i's maps: they wait ('waiting', in no stream)
-- until the job's :frames field pd:<i> (frame i's photon tasks done, counted once per task by the
-- completion that marks it done) reaches G; then they are enqueued. A retried or taken-over photon task
-- completes once, so the count stays right; a failed one fails the job (its waiting tiles are cancelled).
-- A still (no frame_tiles) keeps the per-kind gate: deps:tile, every photon task.

-- G for a photon sequence, else 0.
local function photon_gate_of(jid)
  local jk = jkey(jid)
  if frame_tiles_of(jid) <= 0 or redis.call('HGET', jk, 'after:tile') ~= 'photon' then return 0 end
  local v = redis.call('HMGET', jk, 'photon_passes', 'photon_chunks')
  return math.max(1, tonumber(v[1] or '1')) * math.max(1, tonumber(v[2] or '1'))
end

-- Whether task n of `kind` still waits for its prerequisites (`waits`: the kind's deps count).
local function task_waits(jid, kind, n, waits)
  local g = kind == 'tile' and photon_gate_of(jid) or 0
  if g == 0 then return waits > 0 end
  local i = math.floor(tonumber(n) / frame_tiles_of(jid))
  return tonumber(redis.call('HGET', jkey(jid) .. ':frames', 'pd:' .. i) or '0') < g
end

-- The queued photon tasks from task `from` on that no worker has read yet go to the back of their
-- stream, in task order (same ticket): behind the tiles just enqueued (a stream is FIFO).
local function photons_behind(jid, from)
  local ptk = tkey(jid, 'photon')
  for n = from, total_of(jid, 'photon') - 1 do
    local id, psk = redis.call('HGET', ptk, 'x:' .. n), redis.call('HGET', ptk, 'xs:' .. n)
    if redis.call('HGET', ptk, 's:' .. n) == 'queued' and id and psk
        and not pending(psk, id) and redis.call('XDEL', psk, id) == 1 then
      local nid = redis.call('XADD', psk, '*', 'job', jid, 'kind', 'photon', 'tile', n, 'ticket', redis.call('HGET', ptk, 't:' .. n))
      redis.call('HSET', ptk, 'x:' .. n, nid)
    end
  end
end

-- Frame i's photons are all traced: its waiting tiles are enqueued, and the later frames' photon tasks
-- go behind them (the farm finishes frame i before it traces further ahead). The job's stage is the
-- gather from its first open frame on; `frames_gathering` counts the open frames.
local function open_frame(jid, i, g)
  local jk, ft = jkey(jid), frame_tiles_of(jid)
  local sk = ensure_band(redis.call('HGET', jk, 'priority'))
  local tk = tkey(jid, 'tile')
  local count = 0
  for m = i * ft, i * ft + ft - 1 do
    if redis.call('HGET', tk, 's:' .. m) == 'waiting' then
      enqueue(jid, 'tile', m, sk)
      count = count + 1
    end
  end
  photons_behind(jid, (i + 1) * g)
  local stage = redis.call('HGET', jk, 'label:tile') or 'tile'
  redis.call('HSET', jk, 'stage', stage)
  local open = redis.call('HINCRBY', jk, 'frames_gathering', 1)
  emit(jid, 'stage', {stage = stage, kind = 'tile', tasks = count, index = i, frame = frame_number(jid, i),
    frames_gathering = open, frames = tonumber(redis.call('HGET', jk, 'frames') or '1')})
  ring()
end

-- Photon task n was just marked done (once per task): its frame's count, and the frame opens at G.
-- True when the job has a per-frame gate (the per-kind one is then left alone).
local function photon_frame_done(jid, n)
  local g = photon_gate_of(jid)
  if g == 0 then return false end
  local i = math.floor(tonumber(n) / g)
  if redis.call('HINCRBY', jkey(jid) .. ':frames', 'pd:' .. i, 1) == g then open_frame(jid, i, g) end
  return true
end
