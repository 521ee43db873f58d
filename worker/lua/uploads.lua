-- what a live job holds: its uploads (its workspace and obstacle files; a job stored before
-- obstacles could be uploads names its workspace alone) and its share of its owner's compute
-- budget; and their release: an upload no live job holds any more expires after the
-- retention time
local function uploads(job)
  local raw = redis.call('HGET', job, 'uploads')
  if raw then return cjson.decode(raw) end
  local ws = redis.call('HGET', job, 'workspace')
  if ws and ws ~= '' then return {ws} end
  return {}
end
local function let_go(p, job, jid, retention)
  -- the job's work goes back to its owner's compute budget (a deletion: runs out of memory)
  redis.call('HDEL', p .. 'owner:' .. redis.call('HGET', job, 'owner') .. ':work', jid)
  for _, u in ipairs(uploads(job)) do
    local users = p .. 'ws:' .. u .. ':jobs'
    redis.call('SREM', users, jid)
    if retention > 0 and redis.call('SCARD', users) == 0 then
      redis.call('EXPIRE', p .. 'ws:' .. u, retention)
    end
  end
end
