# clfarm on one Docker host: Redis (AOF on, a password), the API, and workers.
#   export CLFARM_REDIS_PASSWORD=$(openssl rand -hex 32)    (or put it in an .env file; compose refuses to start without it)
#   docker compose up --build          then: CLFARM_URL=http://localhost:8000 clfarm submit scene.json --wait
#   docker compose up --scale worker=8 more workers (on other machines: run `clfarm worker` with
#                                      CLFARM_REDIS_URL, CLFARM_REDIS_PASSWORD and CLFARM_URL pointing here)
# Whoever reaches Redis with its password controls the farm: docs/security.md.
# tests/test_compose.py runs every service's command below on loopback, so these commands are real.
services:
  redis:
    image: redis:7-alpine
    # The password reaches redis-server as config on its stdin (`-`), never on a command line that `ps` shows.
    command:
      - sh
      - -c
      - |
        exec redis-server - --appendonly yes --appendfsync everysec --save "" --dir /data <<EOF
        requirepass $$CLFARM_REDIS_PASSWORD
        EOF
    environment:
      CLFARM_REDIS_PASSWORD: ${CLFARM_REDIS_PASSWORD:?set CLFARM_REDIS_PASSWORD, e.g. openssl rand -hex 32 (docs/security.md)}
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD-SHELL", "REDISCLI_AUTH=\"$$CLFARM_REDIS_PASSWORD\" redis-cli ping | grep -q PONG"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  api:
    build: .
    image: clfarm:latest
    command: ["clfarm", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      CLFARM_REDIS_URL: redis://redis:6379/0
      CLFARM_REDIS_PASSWORD: ${CLFARM_REDIS_PASSWORD:?set CLFARM_REDIS_PASSWORD}
      CLFARM_DATA: /var/lib/clfarm
      CLFARM_LEASE_SECONDS: "30"
      # Set both in the environment (or an .env file) to require tokens: clients use
      # CLFARM_TOKEN, workers CLFARM_WORKER_TOKEN. Empty: no tokens (a private network).
      CLFARM_TOKEN: ${CLFARM_TOKEN:-}
      CLFARM_WORKER_TOKEN: ${CLFARM_WORKER_TOKEN:-}
    volumes:
      - farm-data:/var/lib/clfarm
    ports:
      - "8000:8000"
    depends_on:
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import os, sys, urllib.request as u; t = os.environ.get('CLFARM_WORKER_TOKEN') or os.environ.get('CLFARM_TOKEN'); r = u.Request('http://127.0.0.1:8000/readyz', headers={'Authorization': 'Bearer ' + t} if t else {}); sys.exit(u.urlopen(r, timeout=3).status != 200)"]
      interval: 5s
      timeout: 5s
      retries: 20
    restart: unless-stopped

  worker:
    image: clfarm:latest
    command: ["clfarm", "worker"]
    environment:
      CLFARM_REDIS_URL: redis://redis:6379/0
      CLFARM_REDIS_PASSWORD: ${CLFARM_REDIS_PASSWORD:?set CLFARM_REDIS_PASSWORD}
      CLFARM_URL: http://api:8000
      CLFARM_LEASE_SECONDS: "30"
      CLFARM_WORKER_TOKEN: ${CLFARM_WORKER_TOKEN:-}
      # Tags of these workers (big-mem,avx512): jobs submitted with --require-tags go only to workers with them all.
      CLFARM_WORKER_TAGS: ${CLFARM_WORKER_TAGS:-}
      POCL_CACHE_DIR: /var/cache/clfarm/pocl
      OPENBLAS_NUM_THREADS: "1"
      CLFARM_ASSET_CACHE_DIR: /var/cache/clfarm/assets
    volumes:
      - worker-cache:/var/cache/clfarm
    deploy:
      replicas: 2
    # The worker itself also waits for Redis and the API with backoff (a worker on
    # another machine has no depends_on).
    depends_on:
      api:
        condition: service_healthy
    stop_signal: SIGTERM
    stop_grace_period: 30s
    restart: unless-stopped

volumes:
  redis-data:
  farm-data:
  worker-cache:
