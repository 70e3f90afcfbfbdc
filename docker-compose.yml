# flatcell on one machine: the API on :8000 (which also proxies the workers' 3-D views) and a
# worker (simulated cell), sharing one data volume (SQLite database, images, simulator states,
# replay records). Scale workers: --scale worker=2.
# `docker compose --profile postgres up` runs the same API and workers on PostgreSQL instead,
# with no edit: see x-select-database below.
name: flatcell

# Which database api and worker use, decided as each container starts (Compose cannot make a
# profile change another service's environment, and two api services would both want :8000):
# when the `postgres` service of this project is on the network (the postgres profile is on;
# depends_on below has waited for it to be healthy), FLATCELL_DATABASE_URL becomes
# FLATCELL_POSTGRES_URL; otherwise it stays unset and the SQLite file in the data volume is used.
# The choice sticks to the data volume (/data/.postgres): its images belong to the PostgreSQL
# rows, so a later start without the profile fails on the missing database instead of quietly
# opening an empty SQLite one (`docker compose down -v` starts afresh).
x-select-database: &select-database
  - sh
  - -c
  - |
    if [ -e /data/.postgres ] || getent hosts postgres >/dev/null 2>&1; then
      touch /data/.postgres
      export FLATCELL_DATABASE_URL="$$FLATCELL_POSTGRES_URL"
    fi
    exec "$$@"
  - select-database
x-postgres-url: &postgres-url postgresql+psycopg://flatcell:flatcell@postgres/flatcell
x-needs-postgres: &needs-postgres
  condition: service_healthy
  required: false  # only under the postgres profile

services:
  api:
    build: .
    image: flatcell:latest
    entrypoint: *select-database
    command: ["sh", "-c", "flatcell db upgrade && flatcell bootstrap && flatcell serve"]
    environment:
      FLATCELL_DATA_DIR: /data
      FLATCELL_API_HOST: 0.0.0.0
      FLATCELL_API_PORT: "8000"
      FLATCELL_POSTGRES_URL: *postgres-url
    ports:
      - "8000:8000"
    volumes:
      - flatcell-data:/data
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health')"]
      interval: 10s
      timeout: 3s
      retries: 5
    depends_on:
      postgres: *needs-postgres
    restart: unless-stopped

  worker:
    image: flatcell:latest
    entrypoint: *select-database
    command: ["flatcell", "worker"]
    environment:
      FLATCELL_DATA_DIR: /data
      MUJOCO_GL: egl
      # The 3-D viewer (viser) listens on the compose network only: no port is published.
      # Browsers reach it through the API's /viewer/{worker}/ proxy, which checks the
      # supervisor key; the worker advertises its container hostname to the API.
      FLATCELL_VISER_HOST: 0.0.0.0
      FLATCELL_VISER_PORT: "8080"
      FLATCELL_POSTGRES_URL: *postgres-url
    volumes:
      - flatcell-data:/data
    depends_on:
      api:
        condition: service_healthy  # the API has migrated the database
      postgres: *needs-postgres
    restart: unless-stopped

  postgres:
    image: postgres:16
    profiles: ["postgres"]
    environment:
      POSTGRES_USER: flatcell
      POSTGRES_PASSWORD: flatcell
      POSTGRES_DB: flatcell
    volumes:
      - flatcell-pg:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U flatcell"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

volumes:
  flatcell-data:
  flatcell-pg:
