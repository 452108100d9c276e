"""bench/scale.py's stream writers: durable writes published over ``/ws``, each counted
when its ack (committed to the store) comes back."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time

import websockets
from _scale_procs import timed_clients


async def _ws_writer(port: int, child: str, stop_at: float, window: int, counts: list,
                     lat: list, edges: int = 1):
    """Publish a new sample of ``child``'s edge per message over ``/ws`` (of ``edges``
    edges, ``child``0.. in one batch, when more than one: a robot's tick), at most
    ``window`` unacked; count the edge samples acked (each ack: committed to the store)."""
    async with websockets.connect(f"ws://127.0.0.1:{port}/ws", max_queue=None) as ws:
        sent: dict[int, float] = {}
        room = asyncio.Semaphore(window)
        finished = False

        async def acks():
            async for text in ws:
                msg = json.loads(text)
                if msg.get("op") == "error":
                    raise RuntimeError(text[:300])
                if msg.get("op") == "ack":
                    lat.append(time.perf_counter() - sent.pop(msg["id"]))
                    counts[0] += edges
                    room.release()
                    if finished and not sent:
                        return

        reader = asyncio.create_task(acks())
        i = 0
        while time.perf_counter() < stop_at and not reader.done():
            await room.acquire()
            i += 1
            sent[i] = time.perf_counter()
            one = {"parent": "odom", "child": child, "translation": [i, 0, 0],
                   "rotation": {"rpy": [0, 0, 0]}, "stamp": 1000 + i}
            if edges > 1:
                body = {"transforms": [{**one, "child": f"{child}_{e}"} for e in range(edges)]}
            else:
                body = one
            await ws.send(json.dumps({"op": "publish", "id": i, **body}))
        finished = True
        if sent and not reader.done():
            await asyncio.wait_for(reader, 30)
        else:
            reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await reader


def ws_write_load(ports: list[int], clients: int, seconds: float, tag: str,
                  window: int, edges: int = 1) -> dict:
    return timed_clients(lambda j, stop_at, counts, lat: _ws_writer(
        ports[j % len(ports)], f"{tag}{j}", stop_at, window, counts, lat, edges),
        clients, seconds)
