-- a worker takes a message: what of it is left to do, and its lease marked as running here
-- with one more attempt, unless it has been started max_attempts times already (poison)
local a = cjson.decode(ARGV[1])
local state, cancel = unpack(redis.call('HMGET', KEYS[2], 'state', 'cancel_requested'))
local todo = {}
if not (final(state) or cancel == '1') then
  for _, i in ipairs(a.indices) do
    if redis.call('HEXISTS', KEYS[3], tostring(i)) == 0 then table.insert(todo, i) end
  end
end
if #todo == 0 then
  redis.call('HDEL', KEYS[1], a.mid)
  return {'skip', '[]', '{}'}
end
local raw = redis.call('HGET', KEYS[1], a.mid)
local lease
if raw then lease = cjson.decode(raw) else
  lease = {jid = a.jid, owner = redis.call('HGET', KEYS[2], 'owner'), g = a.g, attempts = 0}
end
lease.indices = a.indices
if lease.attempts >= a.max_attempts then
  return {'poison', cjson.encode(todo), cjson.encode(lease)}
end
lease.attempts = lease.attempts + 1
lease.state, lease.at = 'running', a.now
lease.worker, lease.instance, lease.pid = a.worker, a.instance, a.pid
redis.call('HSET', KEYS[1], a.mid, cjson.encode(lease))
return {'run', cjson.encode(todo), cjson.encode(lease)}
