# flatcell API (and, later, workers) in one image. `docker compose up` builds it.
FROM node:20-bookworm-slim AS frontend
WORKDIR /src/frontend
COPY frontend/package.json frontend/package-lock.json ./
RUN npm ci --no-audit --no-fund
COPY frontend/ ./
RUN npm run build

FROM python:3.11-slim-bookworm
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 MUJOCO_GL=egl \
    FLATCELL_DATA_DIR=/data FLATCELL_API_HOST=0.0.0.0
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libegl1 libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY requirements.lock ./
RUN pip install --no-cache-dir -r requirements.lock
COPY . .
COPY --from=frontend /src/frontend/dist ./frontend/dist
RUN pip install --no-cache-dir --no-deps -e .
VOLUME /data
EXPOSE 8000
CMD ["sh", "-c", "flatcell db upgrade && flatcell bootstrap && flatcell serve"]
