# framegraph service image: the REST service on the embedded SQLite store.
#
#   docker build -t framegraph .
#   docker run -p 127.0.0.1:8000:8000 -v framegraph-data:/data -e FRAMEGRAPH_TOKEN=... framegraph
#
# The store lives in the volume /data (FRAMEGRAPH_STORE); every other setting is a
# FRAMEGRAPH_* environment variable (see api/settings.py).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# The README's install, in a virtualenv of its own: a venv, then pip install of the project.
# A C compiler for that one step builds the optional speedups (framegraph/_speedups.c,
# as on a developer machine and in CI) and leaves the image again with the apt lists.
# Graphviz stays: it draws GET /graph.svg (and /graph.pdf, framegraph view-frames).
RUN python -m venv /opt/venv
ENV PATH="/opt/venv/bin:$PATH"
WORKDIR /src
COPY . .
RUN apt-get update \
    && apt-get install -y --no-install-recommends graphviz \
    && apt-get install -y --no-install-recommends gcc libc6-dev \
    && pip install . \
    && python -c "import framegraph._speedups" \
    && dot -V \
    && apt-get purge -y --auto-remove gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*

# Run as an unprivileged user that owns only the store's directory.
RUN groupadd --system framegraph \
    && useradd --system --gid framegraph --home-dir /data --no-create-home framegraph \
    && mkdir -p /data \
    && chown framegraph:framegraph /data
USER framegraph
WORKDIR /data

ENV FRAMEGRAPH_STORE=/data/framegraph.db
# One BLAS thread per request: a server runs many requests at once, and multithreaded
# OpenBLAS on a busy machine made a 10^6-point transform 40x slower (bench/http.py).
ENV OPENBLAS_NUM_THREADS=1
VOLUME ["/data"]
EXPOSE 8000

# No curl in slim images: the health check is Python's own urllib (non-zero exit on failure).
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import urllib.request,sys; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=3)"]

# Inside the container the service binds every interface; publish the port on loopback
# (docker-compose.yml does) unless the lab network should reach it.
CMD ["framegraph", "serve", "--host", "0.0.0.0", "--port", "8000"]
