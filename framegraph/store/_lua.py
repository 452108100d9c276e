"""The Lua script that commits one write to a Redis store (see :mod:`.redis_store`).

Redis runs a script atomically: nothing else runs between its first and last command, and
with ``appendfsync always`` its effects are fsync'd to the append-only file before any
client sees the reply. The script checks the version the writer validated against,
updates the snapshot keys, bumps the version and appends the change to the stream, or
(on a stale version) changes nothing.

KEYS: version, frames, descriptions, edges, stamps, ttls, stream, token, cleared, robots
(name -> AddRobot record), robot_order (a sorted set: each robot's position, one past
the last one's when added), robot_hints (``["robot","joint"]`` -> angle).
ARGV: base version ('' = unconditional), stream maxlen, touch-set prefix, change payload
(JSON), the write's random token (kept in KEYS[8] and the entry's ``w`` field, so a
replica can tell that the entry of a version is the one it applied), then the
operations, flat:

* ``F name record has_description description``    add or update a frame
* ``E key parent child record stamp ttl``           set an edge ('' stamp: static)
* ``R key parent child``                             remove an edge
* ``X name``                                         remove a frame and its edges
* ``C all`` or ``C n key1 ... keyn``                 clear the samples of every dynamic
  edge, or of those edges (they stay dynamic: ``cleared`` marks them)
* ``B name record hints_prefix``                     add (or replace) a robot
* ``Q name hints_prefix``                            remove a robot
* ``J name n field1 angle1 ... fieldn anglen``       a robot's joint hints (if it exists)

``hints_prefix`` is the start of every ``robot_hints`` field of that robot.

Stamps compare exactly when both are integers (nanoseconds: by length, then as text),
else as numbers.

Returns ``{1, new_version}``, ``{0, current_version}`` when ``base`` is stale, or
``{-1, current_version}`` when the stream holds an entry past the version (the keys were
changed behind framegraph's back); in both refusals nothing was written. Every check
comes before the first write, since Redis does not roll a script back.
"""

WRITE = r"""
local function older(a, b)
  if string.find(a, '^%d+$') and string.find(b, '^%d+$') then
    if #a ~= #b then return #a < #b end
    return a < b
  end
  return tonumber(a) < tonumber(b)
end
local cur = tonumber(redis.call('GET', KEYS[1]) or '0')
if ARGV[1] ~= '' and tonumber(ARGV[1]) ~= cur then
  return {0, cur}
end
local top = redis.call('XREVRANGE', KEYS[7], '+', '-', 'COUNT', 1)[1]
if top and tonumber((string.gsub(top[1], '-.*', ''))) > cur then
  return {-1, cur}  -- the stream is ahead of the version: keys were tampered with
end
local tp = ARGV[3]
local i = 6
local n = #ARGV
while i <= n do
  local op = ARGV[i]
  if op == 'F' then
    redis.call('HSET', KEYS[2], ARGV[i+1], ARGV[i+2])
    if ARGV[i+3] == '1' then redis.call('HSET', KEYS[3], ARGV[i+1], ARGV[i+4]) end
    i = i + 5
  elseif op == 'E' then
    local key, stamp = ARGV[i+1], ARGV[i+5]
    local newer = true
    if stamp ~= '' then
      local old = redis.call('HGET', KEYS[5], key)
      if old and old ~= '' and older(stamp, old) then newer = false end
    end
    if newer then
      redis.call('HSET', KEYS[4], key, ARGV[i+4])
      redis.call('HSET', KEYS[5], key, stamp)
      if stamp == '' then
        redis.call('HDEL', KEYS[6], key)
      elseif ARGV[i+6] ~= '' then
        redis.call('HSET', KEYS[6], key, ARGV[i+6])
      end
      redis.call('SADD', tp .. ARGV[i+2], key)
      redis.call('SADD', tp .. ARGV[i+3], key)
      redis.call('HDEL', KEYS[9], key)
    end
    i = i + 7
  elseif op == 'R' then
    local key = ARGV[i+1]
    redis.call('HDEL', KEYS[4], key)
    redis.call('HDEL', KEYS[5], key)
    redis.call('HDEL', KEYS[6], key)
    redis.call('SREM', tp .. ARGV[i+2], key)
    redis.call('SREM', tp .. ARGV[i+3], key)
    redis.call('HDEL', KEYS[9], key)
    i = i + 4
  elseif op == 'X' then
    local name = ARGV[i+1]
    for _, key in ipairs(redis.call('SMEMBERS', tp .. name)) do
      redis.call('HDEL', KEYS[4], key)
      redis.call('HDEL', KEYS[5], key)
      redis.call('HDEL', KEYS[6], key)
      redis.call('HDEL', KEYS[9], key)
      local pc = cjson.decode(key)
      redis.call('SREM', tp .. pc[1], key)
      redis.call('SREM', tp .. pc[2], key)
    end
    redis.call('DEL', tp .. name)
    redis.call('HDEL', KEYS[2], name)
    redis.call('HDEL', KEYS[3], name)
    i = i + 2
  elseif op == 'C' then
    local keys = {}
    if ARGV[i+1] == 'all' then
      local all = redis.call('HGETALL', KEYS[5])
      for j = 1, #all, 2 do
        if all[j+1] ~= '' then table.insert(keys, all[j]) end
      end
      i = i + 2
    else
      local n = tonumber(ARGV[i+1])
      for j = 1, n do keys[j] = ARGV[i+1+j] end
      i = i + 2 + n
    end
    for _, key in ipairs(keys) do
      local st = redis.call('HGET', KEYS[5], key)
      if st and st ~= '' then
        redis.call('HSET', KEYS[5], key, '')
        redis.call('HSET', KEYS[9], key, '1')
      end
    end
  elseif op == 'B' or op == 'Q' then
    local name, pfx = ARGV[i+1], ARGV[i+(op == 'B' and 3 or 2)]
    for _, f in ipairs(redis.call('HKEYS', KEYS[12])) do
      if string.sub(f, 1, #pfx) == pfx then redis.call('HDEL', KEYS[12], f) end
    end
    if op == 'B' then
      redis.call('HSET', KEYS[10], name, ARGV[i+2])
      local last = redis.call('ZREVRANGE', KEYS[11], 0, 0, 'WITHSCORES')[2]
      redis.call('ZADD', KEYS[11], (tonumber(last) or 0) + 1, name)
      i = i + 4
    else
      redis.call('HDEL', KEYS[10], name)
      redis.call('ZREM', KEYS[11], name)
      i = i + 3
    end
  elseif op == 'J' then
    local n = tonumber(ARGV[i+2])
    if redis.call('HEXISTS', KEYS[10], ARGV[i+1]) == 1 then
      for j = 1, n do
        redis.call('HSET', KEYS[12], ARGV[i+1+2*j], ARGV[i+2+2*j])
      end
    end
    i = i + 3 + 2 * n
  else
    return redis.error_reply('framegraph: unknown operation ' .. tostring(op))
  end
end
local v = redis.call('INCR', KEYS[1])
redis.call('XADD', KEYS[7], 'MAXLEN', '~', ARGV[2], v .. '-0', 'v', v, 'w', ARGV[5],
           'c', ARGV[4])
redis.call('SET', KEYS[8], ARGV[5])
return {1, v}
"""
