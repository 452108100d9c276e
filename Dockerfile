# framegraph service image: the REST service on the embedded SQLite store.
#
#   docker build -t framegraph .
#   docker run -p 127.0.0.1:8000:8000 -v framegraph-data:/data -e FRAMEGRAPH_TOKEN=... framegraph
#
# The store lives in /data (FRAMEGRAPH_STORE); every setting is a FRAMEGRAPH_* environment
# variable (see api/settings.py), FRAMEGRAPH_HOST and FRAMEGRAPH_PORT included: the CMD
# passes no flags, so the environment decides. No token is baked in: set FRAMEGRAPH_TOKEN
# when running (docker-compose.yml requires it).
#
# A bind-mounted /data (-v "$PWD/data:/data") must be writable by the image's user, uid
# and gid 10001 by default: `sudo chown 10001:10001 data`, or build with your own ids
# (docker build --build-arg UID=$(id -u) --build-arg GID=$(id -g) .), or run with
# --user "$(id -u):$(id -g)" (the image works under any uid that can write /data).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

ARG UID=10001
ARG GID=10001

# The README's install, in a virtualenv of its own: a venv, then pip install of the project.
# A C compiler for that one step builds the optional speedups (framegraph/_speedups.c and
# framegraph/_ckernels.c, as on a developer machine and in CI) and leaves the image again
# with the apt lists.
# Graphviz stays: it draws GET /graph.svg (and /graph.pdf, framegraph view-frames).
RUN python -m venv /opt/venv
ENV PATH="/opt/venv/bin:$PATH"
WORKDIR /src

# Dependencies first, pinned by constraints.txt, in a layer of their own: a change to the
# source rebuilds only the layers below.
COPY constraints.txt ./
RUN pip install --no-deps -r constraints.txt

# Then the project. A C compiler for this one step builds the optional speedups
# (framegraph/_speedups.c, as on a developer machine and in CI) and leaves the image again
# with the apt lists; the dependencies are already there (pinned: -c constraints.txt).
COPY . .
RUN apt-get update \
    && apt-get install -y --no-install-recommends graphviz \
    && apt-get install -y --no-install-recommends gcc libc6-dev \
    && pip install -c constraints.txt . \
    && python -c "import framegraph._speedups, framegraph._ckernels" \
    && dot -V \
    && apt-get purge -y --auto-remove gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*

# Run as an unprivileged user (fixed ids, see above) that owns only the store's directory.
RUN groupadd --system --gid "$GID" framegraph \
    && useradd --system --uid "$UID" --gid framegraph --home-dir /data --no-create-home \
       framegraph \
    && mkdir -p /data \
    && chown framegraph:framegraph /data \
    && chmod 0775 /data
USER framegraph
WORKDIR /data

ENV FRAMEGRAPH_STORE=/data/framegraph.db \
    FRAMEGRAPH_HOST=0.0.0.0 \
    FRAMEGRAPH_PORT=8000
# One BLAS thread per request: a server runs many requests at once, and multithreaded
# OpenBLAS on a busy machine made a 10^6-point transform 40x slower (bench/http.py).
ENV OPENBLAS_NUM_THREADS=1
VOLUME ["/data"]
EXPOSE 8000

# No curl in slim images: the health check is Python's own urllib (non-zero exit on
# failure), on the port the service was given.
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import os,urllib.request; urllib.request.urlopen('http://127.0.0.1:' + os.environ.get('FRAMEGRAPH_PORT', '8000') + '/health', timeout=3)"]

# Inside the container the service binds every interface (FRAMEGRAPH_HOST above); publish
# the port on loopback (docker-compose.yml does) unless the lab network should reach it.
CMD ["framegraph", "serve"]
