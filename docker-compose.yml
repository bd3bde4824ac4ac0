# Production-shaped stack: PostgreSQL, Redis, a one-shot migration, the API and two workers
# (one per queue, so that training can move to GPU machines: the PPO and RM jobs whose config says
# "device": "cuda" go to the queue gpu, taken by `dexprefs worker --queues gpu` on such a machine). Usage:
#   DEXPREFS_SECRET_KEY=$(python -c 'import secrets; print(secrets.token_urlsafe(48))') docker compose up -d
#   docker compose run --rm api dexprefs user add admin --role admin
x-dexprefs-env: &dexprefs-env
  DEXPREFS_ENVIRONMENT: production
  DEXPREFS_DATABASE_URL: postgresql+psycopg://dexprefs:dexprefs@postgres:5432/dexprefs
  DEXPREFS_BROKER_URL: redis://redis:6379/0
  DEXPREFS_RESULT_BACKEND: redis://redis:6379/1
  DEXPREFS_DATA_DIR: /data
  DEXPREFS_ARTIFACTS_DIR: /data/artifacts
  DEXPREFS_SECRET_KEY: ${DEXPREFS_SECRET_KEY:?set DEXPREFS_SECRET_KEY}

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: dexprefs
      POSTGRES_PASSWORD: dexprefs
      POSTGRES_DB: dexprefs
    volumes: [pgdata:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U dexprefs"]
      interval: 5s
      retries: 20

  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes"]
    volumes: [redisdata:/data]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      retries: 20

  migrate:
    build: .
    environment: *dexprefs-env
    command: ["dexprefs", "migrate"]
    depends_on:
      postgres: {condition: service_healthy}
    restart: "no"

  api:
    build: .
    environment: *dexprefs-env
    command: ["dexprefs", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "2"]
    ports: ["8000:8000"]
    volumes: [artifacts:/data/artifacts]
    depends_on:
      migrate: {condition: service_completed_successfully}
      redis: {condition: service_healthy}
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://localhost:8000/healthz')"]
      interval: 10s

  worker-sim:
    build: .
    environment: *dexprefs-env
    command: ["dexprefs", "worker", "--queues", "sim", "--concurrency", "2"]
    volumes: [artifacts:/data/artifacts]
    depends_on:
      migrate: {condition: service_completed_successfully}
      redis: {condition: service_healthy}

  worker-train:
    build: .
    environment: *dexprefs-env
    command: ["dexprefs", "worker", "--queues", "train", "--concurrency", "1"]
    volumes: [artifacts:/data/artifacts]
    depends_on:
      migrate: {condition: service_completed_successfully}
      redis: {condition: service_healthy}

volumes:
  pgdata:
  redisdata:
  artifacts:
