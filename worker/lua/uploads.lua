-- the uploads a job holds (its workspace and obstacle files; a job stored before obstacles
-- could be uploads names its workspace alone), and their release: an upload no live job
-- holds any more expires after the retention time
local function uploads(job)
  local raw = redis.call('HGET', job, 'uploads')
  if raw then return cjson.decode(raw) end
  local ws = redis.call('HGET', job, 'workspace')
  if ws and ws ~= '' then return {ws} end
  return {}
end
local function let_go(p, job, jid, retention)
  for _, u in ipairs(uploads(job)) do
    local users = p .. 'ws:' .. u .. ':jobs'
    redis.call('SREM', users, jid)
    if retention > 0 and redis.call('SCARD', users) == 0 then
      redis.call('EXPIRE', p .. 'ws:' .. u, retention)
    end
  end
end
