-- leases of messages the broker refused (a send that raised): each one still queued, that
-- is not yet taken by a worker, is marked unsent, so that the next watchdog pass sends it
-- again at once instead of after the stall limit. Returns how many were marked.
local leases = KEYS[1]
local n = 0
for _, mid in ipairs(ARGV) do
  local raw = redis.call('HGET', leases, mid)
  if raw then
    local lease = cjson.decode(raw)
    if lease.state == 'queued' then
      lease.state = 'unsent'
      redis.call('HSET', leases, mid, cjson.encode(lease))
      n = n + 1
    end
  end
end
return n
