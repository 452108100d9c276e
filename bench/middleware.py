"""Per-request cost of the service's ``ObserveMiddleware`` (request id, metrics, log line).

Direct ASGI calls in a loop, around a trivial app: the app alone, a middleware that only
wraps ``send``, and ObserveMiddleware (its log line disabled, as at ``--log-level
warning``). Run: ``.venv/bin/python bench/middleware.py [N]``.
"""

from __future__ import annotations

import asyncio
import sys
import time
from pathlib import Path

# bench/ holds http.py: run as a script, bench/ would come first on sys.path and shadow
# the standard library's ``http``; import this checkout's packages instead
_BENCH = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _BENCH]
sys.path.insert(0, str(_BENCH.parent))

from framegraph_service.metrics import ServiceMetrics  # noqa: E402
from framegraph_service.observe import ObserveMiddleware  # noqa: E402

SCOPE = {"type": "http", "method": "GET", "path": "/lookup",
         "query_string": b"target=A&source=E", "headers": []}


async def trivial(scope, receive, send):
    await send({"type": "http.response.start", "status": 200, "headers": []})
    await send({"type": "http.response.body", "body": b"{}"})


class Passthrough:
    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        async def wrapped(message):
            await send(message)
        await self.app(scope, receive, wrapped)


async def _receive():
    return {"type": "http.request", "body": b"", "more_body": False}


async def _send(message):
    pass


async def per_call(app, n: int) -> float:
    start = time.perf_counter()
    for _ in range(n):
        await app(dict(SCOPE), _receive, _send)
    return (time.perf_counter() - start) / n * 1e6


async def main(n: int) -> None:
    apps = {"trivial app": trivial, "passthrough middleware": Passthrough(trivial),
            "ObserveMiddleware": ObserveMiddleware(trivial, ServiceMetrics())}
    for _ in range(3):
        figures = [f"{name} {await per_call(app, n):.2f} us" for name, app in apps.items()]
        print(", ".join(figures))


if __name__ == "__main__":
    asyncio.run(main(int(sys.argv[1]) if len(sys.argv) > 1 else 20_000))
