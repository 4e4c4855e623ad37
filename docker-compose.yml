# Local cluster: Redis broker, PostgreSQL, a one-off migration, the API, scalable sampling
# workers and a reducer.   docker compose up --scale worker-sampling=4
name: pidpole

x-pidpole-env: &pidpole-env
  PIDPOLE_DATABASE_URL: postgresql://pidpole:pidpole@postgres:5432/pidpole
  PIDPOLE_BROKER_URL: redis://redis:6379/0
  PIDPOLE_SHARD_SAMPLES: "1048576"
  PIDPOLE_MAX_SAMPLES: "100000000"
  PIDPOLE_API_KEYS: ${PIDPOLE_API_KEYS:-}
  # the names the API is reached by: the published port on this machine, and the service
  # name inside the compose network (add yours, e.g. the machine's name, to reach it remotely)
  PIDPOLE_ALLOWED_HOSTS: ${PIDPOLE_ALLOWED_HOSTS:-localhost,127.0.0.1,::1,api}

services:
  redis:
    image: redis:7-alpine
    # append-only persistence: a restarted broker keeps its queues (the recovery sweep covers
    # what it loses anyway)
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec"]
    volumes:
      - redisdata:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10

  postgres:
    image: postgres:16-alpine
    environment:
      POSTGRES_USER: pidpole
      POSTGRES_PASSWORD: pidpole
      POSTGRES_DB: pidpole
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U pidpole -d pidpole"]
      interval: 5s
      timeout: 3s
      retries: 10

  migrate:
    build: .
    command: ["pidpole", "migrate"]
    environment: *pidpole-env
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  api:
    build: .
    # two server processes: a submission is Python, one core each (README, "With workers")
    command: ["pidpole", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "2"]
    restart: unless-stopped
    environment: *pidpole-env
    ports:
      - "8000:8000"
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz')"]
      interval: 10s
      timeout: 5s
      retries: 5

  worker-sampling:
    build: .
    command: ["pidpole", "worker", "--queues", "sampling", "--concurrency", "2"]
    restart: unless-stopped
    environment: *pidpole-env
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    stop_grace_period: 60s

  worker-reduce:
    build: .
    command: ["pidpole", "worker", "--queues", "reduce", "--concurrency", "1"]
    restart: unless-stopped
    environment: *pidpole-env
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy

volumes:
  pgdata:
  redisdata:
