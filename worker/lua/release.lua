-- hand pending messages to the broker while fewer than `budget` are leased: the owners with
-- pending work take turns, and so do the jobs of each owner; every message handed out gets
-- a lease. Each pass either leases a message or drops an empty job or owner, so it ends.
local budget, now, p = tonumber(ARGV[1]), tonumber(ARGV[2]), ARGV[3]
local leases, owners = p .. 'leases', p .. 'sched:owners'
local out = {}
while redis.call('HLEN', leases) < budget do
  local owner = redis.call('LMOVE', owners, owners, 'LEFT', 'RIGHT')
  if not owner then break end
  local rotation = p .. 'sched:owner:' .. owner
  local jid = redis.call('LMOVE', rotation, rotation, 'LEFT', 'RIGHT')
  local msg = jid and redis.call('LPOP', p .. 'job:' .. jid .. ':pending')
  if msg then
    local m = cjson.decode(msg)
    local mid = jid .. ':' .. m[1] .. ':' .. m[2][1]
    local lease = {jid = jid, owner = owner, g = m[1], indices = m[2], attempts = 0,
                   state = 'queued', at = now}
    local old = redis.call('HGET', leases, mid)
    if old then lease.attempts = cjson.decode(old).attempts end
    redis.call('HSET', leases, mid, cjson.encode(lease))
    table.insert(out, mid)
    table.insert(out, msg)
  else
    if jid then redis.call('LREM', rotation, 0, jid) end
    if redis.call('LLEN', rotation) == 0 then redis.call('LREM', owners, 0, owner) end
  end
end
return out
