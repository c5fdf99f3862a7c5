# The service on one Docker host: PostgreSQL (PostGIS image), the API, N workers, a Rerun hub.
#   docker/build-inputs.sh    # the CA bundle and torch wheel the builds read (docs/DEPLOY.md)
#   docker compose -p autolabel -f docker/compose.yaml up -d --build --scale worker=4
# Runs with Compose v2 (`docker compose`) and Debian's docker-compose 1.29 alike (which is why
# the project name is given with -p: 1.29 reads no top-level `name`).
# Settings are environment variables only (AUTOLABEL_* = server.settings.Settings fields).
# Secrets are files you create, never committed (docker/secrets/, git-ignored), mounted as
# Docker secrets: the database password and the API tokens; the containers' configuration
# (`docker inspect`) holds only their paths. docs/DEPLOY.md walks through it, GPU workers
# (compose.gpu.yaml) and managed PostgreSQL.
x-autolabel-env: &autolabel-env
  # no password here: libpq reads PGPASSWORD, which the entrypoint sets from the secret
  AUTOLABEL_DATABASE_URL: postgresql://autolabel@db:5432/autolabel
  PGPASSWORD_FILE: /run/secrets/db_password
  AUTOLABEL_DATA_DIR: /data
  AUTOLABEL_JOB_MAX_ATTEMPTS: ${AUTOLABEL_JOB_MAX_ATTEMPTS:-3}
  AUTOLABEL_STALLED_AFTER_S: ${AUTOLABEL_STALLED_AFTER_S:-20}
  AUTOLABEL_WORKER_HEARTBEAT_S: ${AUTOLABEL_WORKER_HEARTBEAT_S:-5}

# the image builds' inputs (docker/build-inputs.sh fills them): paths inside the build context;
# AUTOLABEL_BUILD_PIP_CERT= (empty) lets pip use its own CA bundle
x-build-args: &build-args
  BASE_IMAGE: ${AUTOLABEL_BASE_IMAGE:-python:3.11-slim-bookworm}
  PIP_CERT: ${AUTOLABEL_BUILD_PIP_CERT-docker/build-inputs/ca-certificates.crt}
  PIP_INDEX_URL: ${PIP_INDEX_URL:-}

services:
  db:
    # any image with the upstream postgres image's settings: postgis/postgis, or
    # docker/Dockerfile.db (Debian's PostgreSQL + PostGIS) where Docker Hub is out of reach
    image: ${AUTOLABEL_DB_IMAGE:-postgis/postgis:17-3.5}
    environment:
      POSTGRES_USER: autolabel
      POSTGRES_DB: autolabel
      POSTGRES_PASSWORD_FILE: /run/secrets/db_password
    secrets: [db_password]
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U autolabel -d autolabel"]
      interval: 5s
      timeout: 5s
      retries: 12
    # PostgreSQL's fast shutdown (the postgres images' stop signal); it needs seconds, not this
    stop_signal: SIGINT
    stop_grace_period: 30s
    restart: unless-stopped

  api:
    build:
      context: ..
      dockerfile: docker/Dockerfile.server
      args: *build-args
    image: autolabel-server:latest
    init: true
    environment:
      <<: *autolabel-env
      # JSON {"<token>": ["submit", "review"]} in the secret file (docs/DEPLOY.md)
      AUTOLABEL_TOKENS_FILE: /run/secrets/api_tokens
      AUTOLABEL_READ_REQUIRES_TOKEN: ${AUTOLABEL_READ_REQUIRES_TOKEN:-false}
      AUTOLABEL_RERUN_VIEWER_URL: ${AUTOLABEL_RERUN_VIEWER_URL:-http://localhost:9090/}
      AUTOLABEL_RERUN_GRPC_URL: rerun+http://rerun:9876/proxy
    secrets: [db_password, api_tokens]
    volumes:
      - data:/data
    ports:
      # loopback by default (a reverse proxy in front); AUTOLABEL_PUBLISH_ADDRESS=0.0.0.0 opens it
      - "${AUTOLABEL_PUBLISH_ADDRESS:-127.0.0.1}:${AUTOLABEL_API_PORT:-8000}:8000"
    depends_on:
      db:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4)"]
      interval: 10s
      timeout: 5s
      start_period: 30s
      retries: 3
    # SIGTERM: uvicorn finishes the requests in flight, then the process exits
    stop_grace_period: 20s
    restart: unless-stopped

  worker:
    build:
      context: ..
      dockerfile: docker/Dockerfile.worker
      args:
        <<: *build-args
        # "" = torch's CPU wheel from WHEELHOUSE; a CUDA index for GPU images
        TORCH_INDEX_URL: ${TORCH_INDEX_URL:-}
        WHEELHOUSE: ${AUTOLABEL_BUILD_WHEELHOUSE:-docker/build-inputs/wheels}
    image: autolabel-worker:latest
    init: true
    environment:
      <<: *autolabel-env
      AUTOLABEL_DEVICE: ${AUTOLABEL_DEVICE:-auto}
      AUTOLABEL_BATCH_SIZE: ${AUTOLABEL_BATCH_SIZE:-8}
      AUTOLABEL_WORKER_PROCESSES: ${AUTOLABEL_WORKER_PROCESSES:-1}
      # what labels: the shipped model of each log's setting (in the image), a mounted
      # checkpoint (AUTOLABEL_CHECKPOINT, docs/DEPLOY.md), or with true the log's GT map (oracle
      # labels, for pipeline demos and tests only)
      AUTOLABEL_ORACLE: ${AUTOLABEL_ORACLE:-false}
      # `auto` accepts of confident elements (docs/CONFIDENCE.md); never with oracle labels
      AUTOLABEL_AUTO_ACCEPT: ${AUTOLABEL_AUTO_ACCEPT:-true}
      # seconds between each worker's sweeps for stalled jobs (STALLED_AFTER_S above)
      AUTOLABEL_RECOVERY_EVERY_S: ${AUTOLABEL_RECOVERY_EVERY_S:-5}
      AUTOLABEL_RERUN_GRPC_URL: rerun+http://rerun:9876/proxy
    secrets: [db_password]
    volumes:
      - data:/data
    depends_on:
      api:
        condition: service_healthy  # the API ran the migrations
    healthcheck:
      # through the entrypoint: it sets PGPASSWORD from the secret for this check too
      test: ["CMD", "autolabel-entrypoint", "python", "-c", "import os, psycopg; psycopg.connect(os.environ['AUTOLABEL_DATABASE_URL'], connect_timeout=4).close()"]
      interval: 15s
      timeout: 5s
      start_period: 60s
      retries: 3
    # `--scale worker=N`; SIGTERM lets the running job finish, then SIGKILL (the stalled-job
    # recovery then requeues it: docs/SERVICE.md)
    stop_grace_period: 30s
    restart: unless-stopped

  rerun:
    # the hub workers stream recordings to, and a web viewer on :9090: rerun-sdk's binary from
    # the server image (built again from the same Dockerfile: the layers are cached, and
    # compose would otherwise try to pull an image nobody published)
    build:
      context: ..
      dockerfile: docker/Dockerfile.server
      args: *build-args
    init: true
    entrypoint: []
    command: ["rerun", "--serve-web", "--bind", "0.0.0.0", "--port", "9876", "--web-viewer-port", "9090", "--server-memory-limit", "25%"]
    ports:
      - "${AUTOLABEL_PUBLISH_ADDRESS:-127.0.0.1}:${AUTOLABEL_RERUN_WEB_PORT:-9090}:9090"
      - "${AUTOLABEL_PUBLISH_ADDRESS:-127.0.0.1}:${AUTOLABEL_RERUN_GRPC_PORT:-9876}:9876"
    depends_on:
      api:
        condition: service_started
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:9090/', timeout=4)"]
      interval: 10s
      timeout: 5s
      retries: 3
    stop_grace_period: 10s
    restart: unless-stopped

volumes:
  pgdata:
  data:

secrets:
  # mkdir -p -m 700 docker/secrets && openssl rand -hex 24 > docker/secrets/db_password
  # (mode 0644 inside the 0700 folder: the containers' non-root users read the mounted file)
  db_password:
    file: ${AUTOLABEL_DB_PASSWORD_FILE:-./secrets/db_password}
  # echo '{"<submit-token>": ["submit"], "<review-token>": ["review"]}' > docker/secrets/api_tokens
  api_tokens:
    file: ${AUTOLABEL_API_TOKENS_FILE:-./secrets/api_tokens}
