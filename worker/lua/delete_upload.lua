-- an owner's upload deleted unless a queued or running job holds it: 'deleted', 'missing'
-- (no such upload of this owner's) or 'busy' with how many jobs hold it. Deletions only,
-- which Redis runs even when it is out of memory
local owner = redis.call('HGET', KEYS[1], 'owner')
if owner ~= ARGV[1] then return {'missing', 0} end
local users = redis.call('SCARD', KEYS[2])
if users > 0 then return {'busy', users} end
redis.call('DEL', KEYS[1], KEYS[2])
redis.call('HDEL', KEYS[3], ARGV[2])
return {'deleted', 0}
