# crdesign service: API, Celery workers and Flower on one image, Redis as broker and job store.
#   docker compose up --build --scale worker=4
# See docs/DEPLOY.md for the environment, production settings and what survives what.

# One image (same build, same tag) for every Python service.
x-crdesign-image: &crdesign-image
  build:
    context: .
    dockerfile: deploy/Dockerfile
  image: crdesign:latest

x-crdesign-env: &crdesign-env
  CRDESIGN_REDIS_URL: redis://redis:6379/0
  # Development placeholders: CRDESIGN_ENVIRONMENT=production refuses tokens starting with
  # "change-me". Put real ones in docker-compose.override.yml (docs/DEPLOY.md).
  CRDESIGN_API_TOKENS: '{"change-me-alice": "alice", "change-me-bob": "bob"}'
  CRDESIGN_ENVIRONMENT: ${CRDESIGN_ENVIRONMENT:-development}
  # The worker's stop_grace_period (330 s) must stay above the evaluation time limit.
  CRDESIGN_EVAL_TIME_LIMIT: ${CRDESIGN_EVAL_TIME_LIMIT:-300}
  CRDESIGN_STALL_SECONDS: ${CRDESIGN_STALL_SECONDS:-600}
  # No value: taken from the shell when set there, else the service's default applies.
  CRDESIGN_MAX_UPLOAD_BYTES:

services:
  redis:
    image: redis:7
    # AOF keeps jobs and queued tasks across restarts; noeviction because an evicted task or
    # job would be silently lost: at maxmemory writes are refused (the API answers 503) and
    # reads go on. Keep maxmemory below the container's memory (an override file can raise
    # it with the container's limit; docs/DEPLOY.md).
    command: ["redis-server", "--appendonly", "yes", "--maxmemory-policy", "noeviction",
              "--maxmemory", "1gb"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    volumes:
      - redis-data:/data
    restart: unless-stopped

  api:
    <<: *crdesign-image
    command: ["crdesign", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment: *crdesign-env
    # [ADDRESS:]PORT on the host; e.g. CRDESIGN_API_PUBLISH=127.0.0.1:8080 for loopback only.
    ports:
      - "${CRDESIGN_API_PUBLISH:-8000}:8000"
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
    restart: unless-stopped

volumes:
  redis-data:
