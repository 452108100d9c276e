# The lab's framegraph service: docker compose up -d
#
# Copy .env.example to .env and set FRAMEGRAPH_TOKEN to a long random secret first:
# compose refuses to start without it, and the service refuses the example's placeholder.
# The port is published on the host's loopback only. The optional viewer port (the
# service's browser pages for lab screens, on the lab network) is in
# docker-compose.viewer.yml:
#   docker compose -f docker-compose.yml -f docker-compose.viewer.yml up -d
# (then keep the token set, and consider FRAMEGRAPH_READ_TOKEN).
#
# The store is the named volume framegraph-data. To keep it in a host directory instead,
# replace the volume line with "./data:/data" and make ./data writable by the image's user
# (uid 10001: sudo chown 10001:10001 data), or set user: "${UID}:${GID}" below.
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
      # required: compose stops here with this message when .env does not set it
      FRAMEGRAPH_TOKEN: ${FRAMEGRAPH_TOKEN:?set FRAMEGRAPH_TOKEN in .env (see .env.example)}
    healthcheck:
      test: ["CMD", "python", "-c", "import os,urllib.request; urllib.request.urlopen('http://127.0.0.1:' + os.environ.get('FRAMEGRAPH_PORT', '8000') + '/health', timeout=3)"]
      interval: 30s
      timeout: 5s
      start_period: 20s
      retries: 3
    restart: unless-stopped

volumes:
  framegraph-data:
