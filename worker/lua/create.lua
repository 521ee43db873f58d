-- a job, its owner's indexes and work, its idempotency key and its holds on uploads in one step:
-- nothing half-written whatever fails (a full Redis refuses the script's first write)
local a = cjson.decode(ARGV[1])
if a.deadline > 0 then
  local t = redis.call('TIME')
  if tonumber(t[1]) + tonumber(t[2]) / 1e6 > a.deadline then return {'late', ''} end
end
if a.idem then
  local old = redis.call('GET', KEYS[6])
  if old then return {'exists', old} end
end
if a.max_active > 0 and redis.call('SCARD', KEYS[5]) >= a.max_active then
  return {'quota', tostring(redis.call('SCARD', KEYS[5]))}
end
if a.counted and a.max_work > 0 then  -- the owner's compute budget (worker/settings.py)
  local used = 0
  for _, w in ipairs(redis.call('HVALS', KEYS[7])) do used = used + tonumber(w) end
  if used + a.work > a.max_work then return {'budget', tostring(used)} end
end
for _, u in ipairs(a.uploads) do
  if redis.call('EXISTS', a.prefix .. 'ws:' .. u) == 0 then return {'upload', u} end
end
for k, v in pairs(a.mapping) do redis.call('HSET', KEYS[1], k, v) end
redis.call('ZADD', KEYS[2], a.now, a.jid)
redis.call('SADD', KEYS[3], a.jid)
redis.call('SADD', KEYS[4], a.jid)
if a.counted then redis.call('SADD', KEYS[5], a.jid) end
if a.counted and a.work > 0 then redis.call('HSET', KEYS[7], a.jid, a.work) end
if a.idem then redis.call('SET', KEYS[6], a.jid) end
for _, u in ipairs(a.uploads) do
  redis.call('PERSIST', a.prefix .. 'ws:' .. u)
  redis.call('SADD', a.prefix .. 'ws:' .. u .. ':jobs', a.jid)
end
return {'created', a.jid}
