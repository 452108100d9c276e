# Optional: the viewer port. Publishes the service a second time, on every address of
# the host (VIEWER_PORT, default 8080), so the lab's screens can open its pages:
#
#   docker compose -f docker-compose.yml -f docker-compose.viewer.yml up -d
#
# Anyone on the lab network can then reach the whole API on that port: keep
# FRAMEGRAPH_TOKEN set for writes, and set FRAMEGRAPH_READ_TOKEN to close reads too.
services:
  framegraph:
    ports:
      - "${VIEWER_PORT:-8080}:8000"
