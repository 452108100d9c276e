# The lab's framegraph service: docker compose up -d
#
# Copy .env.example to .env and set FRAMEGRAPH_TOKEN first. The port is published on
# the host's loopback only; change "127.0.0.1:8000:8000" to "8000:8000" to let the lab
# network reach it (and then keep FRAMEGRAPH_TOKEN, and consider FRAMEGRAPH_READ_TOKEN).
services:
  framegraph:
    build: .
    image: framegraph:latest
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - framegraph-data:/data
    env_file: .env
    environment:
      FRAMEGRAPH_STORE: /data/framegraph.db
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request,sys; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=3)"]
      interval: 30s
      timeout: 5s
      start_period: 20s
      retries: 3
    restart: unless-stopped

volumes:
  framegraph-data:
