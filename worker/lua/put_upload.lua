-- an upload stored under its new id if its owner's quota allows it, in one step: the
-- owner's uploads still stored (an index of id -> bytes; expired ones are dropped from it
-- here) are counted against max_count and max_bytes (0: no limit). ARGV[2] is the targets'
-- arrays, ARGV[3] the uploaded file. Returns {'stored' or 'quota', uploads, bytes}: the
-- owner's use after it, or the use that refused it
local a = cjson.decode(ARGV[1])
local count, used = 0, 0
local index = redis.call('HGETALL', KEYS[2])
for i = 1, #index, 2 do
  if redis.call('EXISTS', a.prefix .. 'ws:' .. index[i]) == 1 then
    count = count + 1
    used = used + tonumber(index[i + 1])
  else
    redis.call('HDEL', KEYS[2], index[i])
  end
end
if (a.max_count > 0 and count + 1 > a.max_count) or
   (a.max_bytes > 0 and used + a.size > a.max_bytes) then
  return {'quota', count, used}
end
redis.call('HSET', KEYS[1], 'owner', a.owner, 'summary', a.summary, 'meta', a.meta,
           'arrays', ARGV[2])
if a.has_file then redis.call('HSET', KEYS[1], 'file', ARGV[3]) end
if a.retention > 0 then redis.call('EXPIRE', KEYS[1], a.retention) end
redis.call('HSET', KEYS[2], a.wid, a.size)
return {'stored', count + 1, used + a.size}
