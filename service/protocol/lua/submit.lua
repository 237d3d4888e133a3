-- ARGV: P, jid, priority, stages (JSON [{kind, tasks, label, after?}], prerequisites first), client_token,
-- chunk, field, value, ... (the field 'owner' is the submitting user: the client token is an idempotency key
-- per user). Tiles without prerequisites: only the first `chunk` are enqueued here, the rest by lua/enqueue.lua.
-- Returns {'created', jid, tiles left to enqueue} or {'exists', jid}.
local jid, pri, stages, token, chunk = ARGV[2], tonumber(ARGV[3]), cjson.decode(ARGV[4]), ARGV[5], tonumber(ARGV[6])
if not (count_arg(chunk) and chunk >= 1) then return redis.error_reply('submit: chunk must be a whole number >= 1') end
local owner = ''
for i = 7, #ARGV, 2 do if ARGV[i] == 'owner' then owner = ARGV[i + 1] end end
local user = owner_of(owner)
local idem = P .. ':idem:' .. user .. ':' .. token
if token ~= '' then
  local existing = redis.call('GET', idem)
  if not existing and user == 'default' then existing = redis.call('GET', P .. ':token:' .. token) end  -- from before users
  if existing then return {'exists', existing} end
end
local jk = jkey(jid)
local seq = redis.call('INCR', P .. ':seq')
redis.call('HSET', jk, 'id', jid, 'seq', seq, 'priority', pri, 'tiles', 0, 'created_at', NOW,
  'n_queued', 0, 'n_rendering', 0, 'n_done', 0, 'n_failed', 0, 'n_cancelled', 0)
for i = 7, #ARGV, 2 do redis.call('HSET', jk, ARGV[i], ARGV[i + 1]) end
if token ~= '' then
  redis.call('SET', idem, jid)
  redis.call('HSET', jk, 'client_token', token, 'idem_key', idem)
end
redis.call('ZADD', P .. ':jobs', seq, jid)
redis.call('ZADD', P .. ':jobs:owner:' .. user, seq, jid)
set_state(jid, 'queued')
redis.call('HSET', jk, 'chunk', chunk)  -- the clean-up's chunk too (chunk_of)
local sk = ensure_band(pri)
local stage = nil
local left = 0
for _, st in ipairs(stages) do
  local kind, count = st['kind'], tonumber(st['tasks'])
  redis.call('HSET', jk, total_field(kind), count, 'label:' .. kind, st['label'] or kind)
  local waits = 0
  if type(st['after']) == 'string' then
    waits = total_of(jid, st['after'])
    redis.call('HSET', jk, 'after:' .. kind, st['after'], 'deps:' .. kind, waits)
  end
  if kind == 'tile' and waits == 0 then
    redis.call('HINCRBY', jk, cfield(kind, 'queued'), count)  -- see enqueue_chunk
    local _, rest = start_enqueue(jid, chunk)
    left = rest
  else
    for n = 0, count - 1 do
      if waits > 0 then task_state(jid, kind, n, 'waiting') else enqueue(jid, kind, n, sk) end
    end
  end
  if waits == 0 and count > 0 and not stage then stage = st['label'] or kind end
end
redis.call('HSET', jk, 'stage', stage or '')
ring()
return {'created', jid, tostring(left)}
