-- the steps of a running job (start, each generation) in one atomic, guarded write: the
-- designs, run state, status fields, events and the generation's messages appear together
-- or not at all, once (a retried call finds the guard changed), never after the job ended
local a = cjson.decode(ARGV[1])
if final(redis.call('HGET', KEYS[1], 'state')) then return 0 end
if redis.call('HGET', KEYS[1], a.guard[1]) ~= a.guard[2] then return 0 end
for k, v in pairs(a.set) do redis.call('SET', k, v) end
for k, v in pairs(a.hset) do redis.call('HSET', KEYS[1], k, v) end
for _, e in ipairs(a.events) do redis.call('XADD', KEYS[2], '*', 'event', e[1], 'data', e[2]) end
if a.done >= 0 then  -- the generation is recorded: its waiting messages and leases are over
  local later = {}
  for _, m in ipairs(redis.call('LRANGE', KEYS[3], 0, -1)) do
    if cjson.decode(m)[1] > a.done then table.insert(later, m) end
  end
  redis.call('DEL', KEYS[3])
  for _, m in ipairs(later) do redis.call('RPUSH', KEYS[3], m) end
  local mine = a.jid .. ':' .. a.done .. ':'
  for _, mid in ipairs(redis.call('HKEYS', KEYS[6])) do
    if string.sub(mid, 1, #mine) == mine then redis.call('HDEL', KEYS[6], mid) end
  end
end
if #a.messages > 0 then
  for _, m in ipairs(a.messages) do redis.call('RPUSH', KEYS[3], m) end
  if not redis.call('LPOS', KEYS[5], a.jid) then redis.call('RPUSH', KEYS[5], a.jid) end
  -- an owner that had nothing waiting takes the next turn: a small job does not wait
  -- behind a busy owner's turn at each of its generations
  if not redis.call('LPOS', KEYS[4], a.owner) then redis.call('LPUSH', KEYS[4], a.owner) end
end
return 1
