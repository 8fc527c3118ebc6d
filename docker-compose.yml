# swarmdeck scaled out: the backend on PostgreSQL, a Ray cluster for the runs, worker agents
# that claim runs and submit them to Ray (docs/deploy.md).
#
#   cp .env.example .env            # then put random values in it (docs/deploy.md says how)
#   docker compose up -d --build
#   docker compose up -d --scale ray-worker=3 --scale worker=2
#
# Every secret comes from .env; none has a usable default (the backend refuses its
# placeholders, and compose refuses an empty POSTGRES_PASSWORD or RAY_AUTH_TOKEN). The
# dashboard is published on this host's loopback only; see docs/deploy.md to open it wider.

x-swarmdeck-image: &swarmdeck-image
  build: .
  image: swarmdeck:latest

x-ray-auth: &ray-auth
  RAY_AUTH_MODE: token
  RAY_AUTH_TOKEN: ${RAY_AUTH_TOKEN:?set RAY_AUTH_TOKEN in .env (see .env.example)}

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: swarmdeck
      POSTGRES_DB: swarmdeck
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env (see .env.example)}
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U swarmdeck -d swarmdeck"]
      interval: 5s
      timeout: 3s
      retries: 30
    restart: unless-stopped

  # The API, the dashboard and the database's only writer. It migrates the database at start.
  backend:
    <<: *swarmdeck-image
    command: ["swarmdeck", "serve", "--workers", "0"]
    environment:
      DATABASE_URL: postgresql://swarmdeck:${POSTGRES_PASSWORD}@postgres:5432/swarmdeck
      SWARMDECK_HOST: 0.0.0.0
      SWARMDECK_PORT: "8000"
      SWARMDECK_DATA: /data
      SWARMDECK_ADMIN_TOKEN: ${SWARMDECK_ADMIN_TOKEN:?set SWARMDECK_ADMIN_TOKEN in .env}
      SWARMDECK_WORKER_TOKEN: ${SWARMDECK_WORKER_TOKEN:?set SWARMDECK_WORKER_TOKEN in .env}
      SWARMDECK_PUBLIC_URL: ${SWARMDECK_PUBLIC_URL:-http://127.0.0.1:8000}
    ports:
      - "127.0.0.1:${SWARMDECK_PORT:-8000}:8000"
    volumes:
      - swarmdeck-data:/data
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=3)"
      interval: 5s
      timeout: 5s
      retries: 30
    restart: unless-stopped

  # The Ray head: the cluster's control plane. It trains nothing unless RAY_HEAD_CPUS > 0.
  ray-head:
    <<: *swarmdeck-image
    command:
      - ray
      - start
      - --head
      - --block
      - --port=6379
      - --num-cpus=${RAY_HEAD_CPUS:-0}
      - --include-dashboard=false
      - --disable-usage-stats
      - --object-store-memory=200000000
    environment:
      <<: *ray-auth
    shm_size: 512mb
    init: true
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - "import socket; socket.create_connection((socket.gethostname(), 6379), 3)"
      interval: 5s
      timeout: 5s
      retries: 30
    restart: unless-stopped

  # Ray nodes that train the runs; scale them, or start the same on other machines.
  ray-worker:
    <<: *swarmdeck-image
    command:
      - ray
      - start
      - --address=ray-head:6379
      - --block
      - --num-cpus=${RAY_WORKER_CPUS:-2}
      - --disable-usage-stats
      - --object-store-memory=200000000
    environment:
      <<: *ray-auth
    shm_size: 512mb
    init: true
    depends_on:
      ray-head:
        condition: service_healthy
    restart: unless-stopped

  # Worker agents: each claims runs from the backend (URL + worker token) and submits them to
  # Ray. A Ray driver must run on a Ray node, so the container first joins the cluster as a
  # node without CPUs (it trains nothing itself).
  worker:
    <<: *swarmdeck-image
    command:
      - sh
      - -c
      - >-
        ray start --address=ray-head:6379 --num-cpus=0 --num-gpus=0 --disable-usage-stats
        --object-store-memory=100000000
        && exec swarmdeck worker --api http://backend:8000 --ray ray-head:6379
        --slots ${SWARMDECK_WORKER_SLOTS:-2} --data /scratch
    environment:
      <<: *ray-auth
      SWARMDECK_WORKER_TOKEN: ${SWARMDECK_WORKER_TOKEN:?set SWARMDECK_WORKER_TOKEN in .env}
    init: true
    depends_on:
      backend:
        condition: service_healthy
      ray-head:
        condition: service_healthy
    restart: unless-stopped

volumes:
  postgres-data:
  swarmdeck-data:
