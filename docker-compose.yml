# flatcell on one machine: the API on :8000 (which also proxies the workers' 3-D views) and a
# worker (simulated cell), sharing one data volume (SQLite database, images, simulator states,
# replay records). Scale workers: --scale worker=2.
# `docker compose --profile postgres up` runs it on PostgreSQL instead (set the URL below).
name: flatcell

services:
  api:
    build: .
    image: flatcell:latest
    command: ["sh", "-c", "flatcell db upgrade && flatcell bootstrap && flatcell serve"]
    environment:
      FLATCELL_DATA_DIR: /data
      FLATCELL_API_HOST: 0.0.0.0
      FLATCELL_API_PORT: "8000"
      # FLATCELL_DATABASE_URL: postgresql+psycopg://flatcell:flatcell@postgres/flatcell
    ports:
      - "8000:8000"
    volumes:
      - flatcell-data:/data
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health')"]
      interval: 10s
      timeout: 3s
      retries: 5
    restart: unless-stopped

  worker:
    image: flatcell:latest
    command: ["flatcell", "worker"]
    environment:
      FLATCELL_DATA_DIR: /data
      MUJOCO_GL: egl
      # The 3-D viewer (viser) listens on the compose network only: no port is published.
      # Browsers reach it through the API's /viewer/{worker}/ proxy, which checks the
      # supervisor key; the worker advertises its container hostname to the API.
      FLATCELL_VISER_HOST: 0.0.0.0
      FLATCELL_VISER_PORT: "8080"
      # FLATCELL_DATABASE_URL: postgresql+psycopg://flatcell:flatcell@postgres/flatcell
    volumes:
      - flatcell-data:/data
    depends_on:
      api:
        condition: service_healthy  # the API has migrated the database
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

volumes:
  flatcell-data:
  flatcell-pg:
