# ghost on one host: Prefect server + Postgres, an S3-compatible store (MinIO), a CPU worker,
# a one-shot job that registers prefect.yaml's deployments, and (profile "gpu") a CUDA worker.
#
#   cp docker/env.example docker/.env   # then put real secrets in docker/.env (never commit it)
#   docker compose -f docker/compose.yaml up -d --build
#   docker compose -f docker/compose.yaml --profile gpu up -d     # also the training worker
#
# Ports are published on 127.0.0.1 only; the API sits behind basic auth (PREFECT_AUTH).
name: ghost

x-prefect-client-env: &prefect_client_env
  PREFECT_API_URL: http://prefect-server:4200/api
  PREFECT_API_AUTH_STRING: ${PREFECT_AUTH:?set PREFECT_AUTH=user:password in docker/.env}
  PREFECT_SERVER_ANALYTICS_ENABLED: "false"

x-store-env: &store_env
  AWS_ACCESS_KEY_ID: ${MINIO_ROOT_USER:?set MINIO_ROOT_USER in docker/.env}
  AWS_SECRET_ACCESS_KEY: ${MINIO_ROOT_PASSWORD:?set MINIO_ROOT_PASSWORD in docker/.env}
  AWS_DEFAULT_REGION: us-east-1
  AWS_ENDPOINT_URL: http://minio:9000
  GHOST_STORE: s3://ghost/store
  GHOST_INBOX: s3://ghost/inbox/*.mp4

services:
  postgres:
    image: postgres:16-alpine
    environment:
      POSTGRES_USER: prefect
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in docker/.env}
      POSTGRES_DB: prefect
    volumes: [postgres:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U prefect -d prefect"]
      interval: 5s
      retries: 20

  prefect-server:
    image: prefecthq/prefect:3.9.1-python3.11
    command: ["prefect", "server", "start", "--host", "0.0.0.0", "--port", "4200"]
    environment:
      PREFECT_API_DATABASE_CONNECTION_URL: postgresql+asyncpg://prefect:${POSTGRES_PASSWORD}@postgres:5432/prefect
      PREFECT_SERVER_API_AUTH_STRING: ${PREFECT_AUTH}
      PREFECT_SERVER_ANALYTICS_ENABLED: "false"
      PREFECT_UI_API_URL: http://127.0.0.1:4200/api
    ports: ["127.0.0.1:4200:4200"]
    depends_on:
      postgres: {condition: service_healthy}
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:4200/api/health')"]
      interval: 5s
      retries: 30

  minio:
    image: minio/minio:RELEASE.2025-04-22T22-12-26Z
    command: ["server", "/data", "--console-address", ":9001"]
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD}
    ports: ["127.0.0.1:9000:9000", "127.0.0.1:9001:9001"]
    volumes: [minio:/data]
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 5s
      retries: 20

  # Bucket for the store and the inbox, then the pools and deployments; exits when done.
  setup:
    build: {context: .., dockerfile: docker/worker.Dockerfile}
    image: ghost-worker
    environment:
      <<: [*prefect_client_env, *store_env]
      GHOST_REPO: /opt/ghost
      GHOST_TRAIN_POOL: ghost-gpu
    command:
      - sh
      - -ec
      - |
        python -c "import s3fs; fs = s3fs.S3FileSystem(); fs.exists('ghost') or fs.mkdir('ghost')"
        prefect work-pool create ghost-process --type process --overwrite
        prefect work-pool create ghost-gpu --type process --overwrite
        prefect --no-prompt deploy --all
    depends_on:
      prefect-server: {condition: service_healthy}
      minio: {condition: service_healthy}
    restart: "no"

  worker:
    image: ghost-worker
    build: {context: .., dockerfile: docker/worker.Dockerfile}
    environment:
      <<: [*prefect_client_env, *store_env]
    volumes: [prefect-results:/var/lib/ghost/prefect]
    depends_on:
      setup: {condition: service_completed_successfully}
    restart: unless-stopped

  train-worker:
    profiles: [gpu]
    image: ghost-train-cuda
    build: {context: .., dockerfile: docker/train-cuda.Dockerfile}
    environment:
      <<: [*prefect_client_env, *store_env]
    volumes: [prefect-results:/var/lib/ghost/prefect, runs:/opt/ghost/data/runs]
    deploy:
      resources:
        reservations:
          devices: [{driver: nvidia, count: all, capabilities: [gpu]}]
    depends_on:
      setup: {condition: service_completed_successfully}
    restart: unless-stopped

volumes:
  postgres:
  minio:
  prefect-results:
  runs:
