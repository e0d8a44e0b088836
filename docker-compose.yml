# ---------------------------------------------------------------------------------------------
# `docker-compose --profile cluster up`: the shared-lab topology. PostgreSQL holds the history,
# two app replicas share it and one signals volume behind an nginx reverse proxy
# (http://localhost:8080), and sweep members run on a Dask scheduler with its workers.
# The default `docker-compose up` (service enginebench below: one container, SQLite on a volume)
# is unchanged: every other service is in the profile.
x-cluster-app: &cluster-app
  build:
    context: .
    args:
      EXTRAS: "[cluster]"
  image: enginebench-cluster:0.1.0
  profiles: ["cluster"]
  environment:
    ENGINEBENCH_DATA_DIR: /data
    ENGINEBENCH_DATABASE_URL: postgresql+psycopg://enginebench:enginebench@postgres:5432/enginebench
    ENGINEBENCH_DASK_SCHEDULER: tcp://dask-scheduler:8786
    ENGINEBENCH_ALLOWED_ORIGINS: '["http://localhost:8080"]'
    ENGINEBENCH_TRUSTED_PROXY_IPS: "*"  # the replicas publish no port: only nginx reaches them
    NUMBA_CACHE_DIR: /data/numba-cache
  volumes:
    - cluster-data:/data
  depends_on:
    postgres:
      condition: service_healthy
    dask-scheduler:
      condition: service_started
  restart: unless-stopped
  healthcheck:
    test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health')"]
    interval: 30s
    timeout: 5s
    retries: 3

services:
  enginebench:
    build: .
    image: enginebench:0.1.0
    ports:
      - "8000:8000"
    environment:
      # The image's CMD passes no flags, so these settings take effect (server/settings.py lists all).
      ENGINEBENCH_HOST: 0.0.0.0
      ENGINEBENCH_PORT: "8000"
      ENGINEBENCH_DATA_DIR: /data
      # Published beyond loopback: logins are required, and the server refuses to start without an admin.
      # Create one first: docker compose run --rm enginebench enginebench users add admin --role admin --data-dir /data
      ENGINEBENCH_AUTH: "on"
      # Host names the dashboard is reached under (DNS-rebinding defence); add the machine's own name.
      ENGINEBENCH_ALLOWED_HOSTS: '["127.0.0.1", "localhost"]'
    volumes:
      - enginebench-data:/data
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health')"]
      interval: 30s
      timeout: 5s
      retries: 3

  postgres:
    image: postgres:15
    profiles: ["cluster"]
    environment:
      POSTGRES_USER: enginebench
      POSTGRES_PASSWORD: enginebench
      POSTGRES_DB: enginebench
    volumes:
      - cluster-postgres:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "enginebench", "-d", "enginebench"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  dask-scheduler:
    image: enginebench-cluster:0.1.0
    build:
      context: .
      args:
        EXTRAS: "[cluster]"
    profiles: ["cluster"]
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--no-dashboard"]
    restart: unless-stopped

  dask-worker:
    image: enginebench-cluster:0.1.0
    profiles: ["cluster"]
    command: ["dask", "worker", "tcp://dask-scheduler:8786", "--nworkers", "2", "--nthreads", "1", "--no-dashboard"]
    environment:
      NUMBA_CACHE_DIR: /data/numba-cache
    volumes:
      - cluster-data:/data
    depends_on:
      - dask-scheduler
    restart: unless-stopped

  app1:
    <<: *cluster-app

  app2:
    <<: *cluster-app

  proxy:
    image: nginx:1.27-alpine
    profiles: ["cluster"]
    ports:
      - "8080:80"
    volumes:
      - ./deploy/nginx-cluster.conf:/etc/nginx/conf.d/default.conf:ro
    depends_on:
      - app1
      - app2
    restart: unless-stopped

volumes:
  enginebench-data:
  cluster-data:
  cluster-postgres:
