# Several hosts sharing one Redis (docs/DEPLOY.md, "Several hosts"): merged on the host that
# runs Redis, it publishes Redis (password required, as always) on one address of that host,
# which the other hosts' workers reach:
#   docker compose -f docker-compose.yml -f deploy/docker-compose.redis-shared.yml up -d
# (or docker-compose, Compose 1.29, with the same arguments)
# CRDESIGN_REDIS_SHARED_BIND: that address, a private one (never 0.0.0.0 on a public network);
# CRDESIGN_REDIS_SHARED_PORT: the port there (6379), which the workers dial as CRDESIGN_REDIS_PORT.
services:
  redis:
    ports:
      - "${CRDESIGN_REDIS_SHARED_BIND:?set CRDESIGN_REDIS_SHARED_BIND (the address other hosts reach Redis on)}:${CRDESIGN_REDIS_SHARED_PORT:-6379}:6379"
