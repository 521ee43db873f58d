-- store one evaluation once (not after the job ended), count it once, and report how many
-- of its generation are in; ARGV[5]: its bucket's field of the evaluation-time histogram
if final(redis.call('HGET', KEYS[1], 'state')) then return {0, 0} end
local new = redis.call('HSETNX', KEYS[2], ARGV[1], ARGV[2])
local count = redis.call('HLEN', KEYS[2])
redis.call('HSET', KEYS[1], 'progress_at', ARGV[3])
if new == 1 then
  redis.call('HINCRBY', KEYS[1], 'evaluations_done', 1)
  local longest = tonumber(redis.call('HGET', KEYS[1], 'eval_max') or '0')
  if tonumber(ARGV[4]) > longest then redis.call('HSET', KEYS[1], 'eval_max', ARGV[4]) end
  redis.call('HINCRBY', KEYS[3], 'evaluations', 1)
  redis.call('HINCRBYFLOAT', KEYS[3], 'eval_seconds', ARGV[4])
  if ARGV[5] ~= '' then redis.call('HINCRBY', KEYS[3], ARGV[5], 1) end
end
return {new, count}
