# Scale out: three framegraph replicas sharing one Redis store, behind HAProxy.
#
#   cp .env.example .env        # and set FRAMEGRAPH_TOKEN
#   docker compose -f docker-compose.scale.yml up -d --build
#
# Redis keeps its append-only file on a volume with "appendfsync always" (the durable
# setting: a write the service acknowledged is on disk, and survives a kill -9 of Redis).
# Every replica loads the graph from Redis and follows Redis' stream of writes; HAProxy
# (deploy/haproxy.cfg) spreads requests over them. Valkey works the same: swap the image
# for valkey/valkey:7 and the command's redis-server for valkey-server.
x-replica: &replica
  build: .
  image: framegraph:latest
  env_file: .env
  environment:
    FRAMEGRAPH_STORE: redis://redis:6379/0
  depends_on:
    redis:
      condition: service_healthy
  healthcheck:
    test: ["CMD", "python", "-c", "import os,urllib.request; urllib.request.urlopen('http://127.0.0.1:' + os.environ.get('FRAMEGRAPH_PORT', '8000') + '/health', timeout=3)"]
    interval: 10s
    timeout: 5s
    start_period: 20s
    retries: 3
  restart: unless-stopped

services:
  redis:
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "always", "--save", ""]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  replica1: *replica
  replica2: *replica
  replica3: *replica

  balancer:
    image: haproxy:2.8-alpine
    volumes:
      - ./deploy/haproxy.cfg:/usr/local/etc/haproxy/haproxy.cfg:ro
    ports:
      - "127.0.0.1:8000:8000"
    depends_on:
      replica1:
        condition: service_healthy
      replica2:
        condition: service_healthy
      replica3:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8000/health"]
      interval: 10s
      timeout: 5s
      retries: 3
    restart: unless-stopped

volumes:
  redis-data:
