-- a job's end: final status and events, its result, the per-generation records and pending
-- work deleted (with a.keep, a cancelled run's kept to expire), its leases and holds released,
-- expiry set; one atomic step, so a cancel racing the last generation has exactly one winner
-- and a reader never sees a final state without the events and result that go with it
local a = cjson.decode(ARGV[1])
local job = KEYS[1]
if final(redis.call('HGET', job, 'state')) then return 0 end
local owner = redis.call('HGET', job, 'owner')
local idem = redis.call('HGET', job, 'idem')
for k, v in pairs(a.fields) do redis.call('HSET', job, k, v) end
for _, e in ipairs(a.events) do redis.call('XADD', KEYS[2], '*', 'event', e[1], 'data', e[2]) end
if a.result ~= '' then redis.call('SET', KEYS[3], a.result) end
local base = a.prefix .. 'job:' .. a.jid
if a.history ~= '' then redis.call('SET', base .. ':history', a.history) end
local g = 0
if a.keep then
  -- a cancelled run: its state and recorded results stay, for a worker to certify its best
  -- so far and save it for a resume (engine.settle_cancelled); they expire in any case
  while redis.call('EXISTS', base .. ':pop:' .. g, base .. ':res:' .. g) > 0 do
    for _, k in ipairs({base .. ':pop:' .. g, base .. ':res:' .. g}) do
      if a.retention > 0 then redis.call('EXPIRE', k, a.retention) end
    end
    g = g + 1
  end
  if a.retention > 0 then redis.call('EXPIRE', base .. ':run', a.retention) end
  redis.call('DEL', base .. ':pending')
else
  while redis.call('DEL', base .. ':pop:' .. g, base .. ':res:' .. g) > 0 do g = g + 1 end
  redis.call('DEL', base .. ':run', base .. ':pending')
end
local rotation = a.prefix .. 'sched:owner:' .. owner
redis.call('LREM', rotation, 0, a.jid)
if redis.call('LLEN', rotation) == 0 then
  redis.call('LREM', a.prefix .. 'sched:owners', 0, owner)
end
local mine = a.jid .. ':'
for _, mid in ipairs(redis.call('HKEYS', a.prefix .. 'leases')) do
  if string.sub(mid, 1, #mine) == mine then redis.call('HDEL', a.prefix .. 'leases', mid) end
end
redis.call('SREM', a.prefix .. 'owner:' .. owner .. ':active', a.jid)
redis.call('SREM', a.prefix .. 'jobs:active', a.jid)
let_go(a.prefix, job, a.jid, a.retention)
if a.retention > 0 then
  for _, k in ipairs({job, KEYS[2], KEYS[3], base .. ':history'}) do
    redis.call('EXPIRE', k, a.retention)
  end
  if idem and idem ~= '' then redis.call('EXPIRE', idem, a.retention) end
  redis.call('ZADD', a.prefix .. 'jobs:expiry', a.now + a.retention,
             cjson.encode({owner, a.jid}))
end
return 1
