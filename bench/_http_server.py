"""The server of ``bench/http.py``: the real app plus two bare endpoints, bench only.

    python bench/_http_server.py PORT [--profile FILE] [--frames N]

Builds ``api.create_app(Settings(store=":memory:", demo=True))`` (the course notes' demo
frames A..E, table, camera, image) and adds, to that same app and process:

* ``GET /bench/constant``: a precomputed ``bytes`` Response exactly as long as the
  ``GET /lookup?target=A&source=E`` answer (the floor for a small JSON answer: routing,
  middleware, h11 and the event loop, no dependencies, no query parsing, no lookup);
* ``POST /bench/echo``: the request body as is, with its Content-Type (the floor for a
  large body: reading it and writing it back).

It also adds one dynamic edge ``E -> robot`` to that app's graph (:func:`add_dynamic_edge`:
101 samples at 0.0, 0.1, ..., 10.0 s of a rigid motion), so that ``GET
/lookup?target=A&source=robot&time=t`` is a 5-edge path, the last one interpolated.

``--frames N`` also adds a random static tree of N frames under ``A`` (``wt_0`` ...,
seeded), so that a lookup of a missing frame searches a large graph (``bench/http.py
--wait``).

These routes and the edges exist only here; the service (``api/``) has none. ``--profile FILE``
runs the server under cProfile and writes the stats to FILE when it stops (SIGTERM or
SIGINT); ``bench/http.py --profile`` uses it.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import random
import signal
import sys
from pathlib import Path

# bench/ holds http.py: run as a script from there, bench/ comes first on sys.path and
# would shadow the standard library's ``http`` package (httpx, uvicorn need it).
_BENCH = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _BENCH]
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import uvicorn  # noqa: E402
from fastapi import Request  # noqa: E402
from fastapi.responses import Response  # noqa: E402
from framegraph_service import Settings, create_app  # noqa: E402
from framegraph_service.routers._common import json_response  # noqa: E402

from framegraph.transform import Transform  # noqa: E402
from framegraph.wire import lookup_to_wire  # noqa: E402

LOOKUP = ("A", "E")


def add_dynamic_edge(graph) -> None:
    """``E -> robot``: 101 samples, every 0.1 s from 0 to 10 s (the default
    ``cache_duration`` keeps them all), of a turning and moving rigid body."""
    for k in range(101):
        t = k / 10
        T = Transform.from_rpy([0.3 * t, 0.2 * math.sin(t), 0.5 * t], [t, 0.5 * t, 1.0])
        graph.set_transform("E", "robot", T, t)


def add_tree(graph, n: int, seed: int = 0) -> None:
    """A random static tree of ``n`` frames ``wt_i`` under ``A``, in batches of 1,000."""
    rng = random.Random(seed)
    names = ["A"] + [f"wt_{i}" for i in range(n)]
    items = []
    for i in range(1, n + 1):
        T = Transform.from_rpy([rng.uniform(-3, 3) for _ in range(3)],
                               [rng.uniform(-2, 2) for _ in range(3)])
        items.append({"parent": names[rng.randrange(i)], "child": names[i], "transform": T})
    for k in range(0, n, 1000):
        graph.set_transforms(items[k:k + 1000])


def build_app(frames: int = 0):
    app = create_app(Settings(store=":memory:", demo=True))
    add_dynamic_edge(app.state.graph)
    if frames:
        add_tree(app.state.graph, frames)
    # the same bytes the lookup endpoint would send, computed once
    answer = json_response(lookup_to_wire(app.state.graph.lookup(*LOOKUP))).body
    constant = b"{" + b" " * (len(answer) - 2) + b"}"
    assert len(constant) == len(answer)

    @app.get("/bench/constant", include_in_schema=False)
    async def bench_constant():
        return Response(constant, media_type="application/json")

    @app.post("/bench/echo", include_in_schema=False)
    async def bench_echo(request: Request):
        body = await request.body()
        return Response(body, media_type=request.headers.get("content-type"))

    return app


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("port", type=int)
    p.add_argument("--profile", help="write cProfile stats here when the server stops")
    p.add_argument("--frames", type=int, default=0, help="a random static tree of N frames")
    args = p.parse_args()
    app = build_app(args.frames)
    config = uvicorn.Config(app, host="127.0.0.1", port=args.port, log_level="warning",
                            access_log=False)
    server = uvicorn.Server(config)
    if not args.profile:
        server.run()
        return 0
    prof = cProfile.Profile()
    # uvicorn re-raises the SIGTERM it caught once it has shut down; with the default
    # handler that would end the process before the stats are written
    signal.signal(signal.SIGTERM, lambda *_: setattr(server, "should_exit", True))
    prof.enable()
    try:
        server.run()
    finally:
        prof.disable()
        prof.dump_stats(args.profile)
    return 0


if __name__ == "__main__":
    sys.exit(main())
