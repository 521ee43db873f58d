-- a job that never started removed with its index entries, idempotency key and hold on its
-- upload: deletions only, which Redis runs even when it is out of memory
local p, jid, retention = ARGV[1], ARGV[2], tonumber(ARGV[3])
local owner, idem = unpack(redis.call('HMGET', KEYS[1], 'owner', 'idem'))
if not owner then return 0 end
let_go(p, KEYS[1], jid, retention)
redis.call('DEL', KEYS[1], KEYS[1] .. ':events')
redis.call('ZREM', p .. 'owner:' .. owner .. ':jobs', jid)
redis.call('SREM', p .. 'owner:' .. owner .. ':active', jid)
redis.call('SREM', p .. 'jobs:all', jid)
redis.call('SREM', p .. 'jobs:active', jid)
if idem and idem ~= '' then redis.call('DEL', idem) end
return 1
