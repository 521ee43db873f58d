# crdesign service: API, Celery workers and Flower on one image, Redis as broker and job store.
#   docker compose up -d --build --scale worker=4      (Compose 1.29: docker-compose ...)
# Production unless CRDESIGN_ENVIRONMENT=development is set; CRDESIGN_REDIS_PASSWORD and, in
# production, CRDESIGN_API_TOKENS come from the shell or a .env file beside this one.
# See docs/DEPLOY.md for the environment, the bounds, the runbooks and what survives what.

# One image (same build, same tag) for every Python service.
x-crdesign-image: &crdesign-image
  build:
    context: .
    dockerfile: deploy/Dockerfile
  image: ${CRDESIGN_IMAGE:-crdesign:0.1.0}

# Every container's log rotated: at most max-file files of max-size each (json-file driver,
# which `docker compose logs` reads).
x-logging: &logging
  driver: json-file
  options:
    max-size: ${CRDESIGN_LOG_MAX_SIZE:-10m}
    max-file: "${CRDESIGN_LOG_MAX_FILE:-5}"

x-crdesign-env: &crdesign-env
  # CRDESIGN_REDIS_HOST: another host's Redis for a host of workers only (docs/DEPLOY.md)
  CRDESIGN_REDIS_URL: redis://:${CRDESIGN_REDIS_PASSWORD:?set CRDESIGN_REDIS_PASSWORD (docs/DEPLOY.md)}@${CRDESIGN_REDIS_HOST:-redis}:${CRDESIGN_REDIS_PORT:-6379}/0
  # Fail closed: production, which refuses tokens starting with "change-me" or shorter than
  # 16 characters (and the built-in change-me-dev when no tokens are given), in every process.
  CRDESIGN_ENVIRONMENT: ${CRDESIGN_ENVIRONMENT:-production}
  # No value: taken from the shell or .env when set there, else the service's default applies.
  CRDESIGN_API_TOKENS:
  CRDESIGN_API_TOKENS_FILE:
  # 2 builders of at most this much address space each stay under the API's memory limit.
  CRDESIGN_BUILD_MEMORY_MB: ${CRDESIGN_BUILD_MEMORY_MB:-1536}
  # The worker's stop_grace_period (330 s) must stay above the evaluation time limit.
  CRDESIGN_EVAL_TIME_LIMIT: ${CRDESIGN_EVAL_TIME_LIMIT:-300}
  CRDESIGN_STALL_SECONDS: ${CRDESIGN_STALL_SECONDS:-600}
  CRDESIGN_MAX_UPLOAD_BYTES:
  CRDESIGN_METRICS_TOKEN:

services:
  redis:
    image: redis:7
    # AOF keeps jobs and queued tasks across restarts; noeviction because an evicted task or
    # job would be silently lost: at maxmemory writes are refused (the API answers 503) and
    # reads go on. maxmemory stays below the container's memory limit, leaving room for the
    # copy-on-write of an AOF rewrite or BGSAVE (docs/DEPLOY.md).
    command: ["redis-server", "--appendonly", "yes", "--maxmemory-policy", "noeviction",
              "--maxmemory", "${CRDESIGN_REDIS_MAXMEMORY:-1gb}",
              "--requirepass", "${CRDESIGN_REDIS_PASSWORD:?set CRDESIGN_REDIS_PASSWORD}"]
    # redis-cli reads the password from REDISCLI_AUTH: the healthcheck and `exec redis redis-cli`
    environment:
      REDISCLI_AUTH: ${CRDESIGN_REDIS_PASSWORD:?set CRDESIGN_REDIS_PASSWORD}
    # PONG only: a Redis that answers NOAUTH (wrong or missing password) is unhealthy
    healthcheck:
      test: ["CMD-SHELL", "redis-cli ping | grep -qx PONG"]
      interval: 5s
      timeout: 3s
      retries: 10
    volumes:
      - redis-data:/data
    mem_limit: ${CRDESIGN_REDIS_MEMORY:-2g}
    cpus: ${CRDESIGN_REDIS_CPUS:-1}
    logging: *logging
    restart: unless-stopped

  api:
    <<: *crdesign-image
    command: ["crdesign", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment: *crdesign-env
    # On the host's loopback unless CRDESIGN_BIND names another address (0.0.0.0: every
    # interface, e.g. behind a TLS proxy on another host).
    ports:
      - "${CRDESIGN_BIND:-127.0.0.1}:${CRDESIGN_API_PORT:-8000}:8000"
    depends_on:
      redis:
        condition: service_healthy
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=3)
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s
    mem_limit: ${CRDESIGN_API_MEMORY:-4g}
    cpus: ${CRDESIGN_API_CPUS:-1}
    logging: *logging
    restart: unless-stopped

  # No container_name: `docker compose up --scale worker=N` runs N of these, one evaluation each.
  worker:
    <<: *crdesign-image
    command: ["crdesign", "worker", "--concurrency", "1"]
    environment: *crdesign-env
    depends_on:
      redis:
        condition: service_healthy
    # SIGTERM is Celery's warm shutdown: the running evaluation (capped by
    # CRDESIGN_EVAL_TIME_LIMIT, 300 s) finishes before the container is killed.
    stop_grace_period: 330s
    # one evaluation at a time (a few hundred MiB); as deploy/k8s/'s worker limit
    mem_limit: ${CRDESIGN_WORKER_MEMORY:-1536m}
    cpus: ${CRDESIGN_WORKER_CPUS:-1}
    logging: *logging
    restart: unless-stopped

  # Monitoring UI, unauthenticated: published on the host's loopback only.
  flower:
    <<: *crdesign-image
    command: ["celery", "-A", "worker.celery_app:app", "flower", "--port=5555"]
    environment: *crdesign-env
    ports:
      - "127.0.0.1:${CRDESIGN_FLOWER_PORT:-5555}:5555"
    depends_on:
      redis:
        condition: service_healthy
    mem_limit: 512m
    cpus: 0.5
    logging: *logging
    restart: unless-stopped

volumes:
  redis-data:
