"""Helpers for the stream tests: a real WebSocket client (websockets' sync API) on /ws."""

from __future__ import annotations

import json

from websockets.sync.client import connect

__all__ = ["ws_url", "open_ws", "send", "recv", "recv_until", "sync_point"]

TIMEOUT = 20.0


def ws_url(base_url: str, path: str = "/ws") -> str:
    return base_url.replace("http://", "ws://", 1) + path


def open_ws(base_url: str, path: str = "/ws", **kwargs):
    return connect(ws_url(base_url, path), open_timeout=TIMEOUT, **kwargs)


def send(ws, **msg) -> None:
    ws.send(json.dumps(msg))


def recv(ws) -> dict:
    return json.loads(ws.recv(timeout=TIMEOUT))


def recv_until(ws, pred, limit: int = 10_000) -> tuple[dict, list[dict]]:
    """The first message matching ``pred`` and the ones before it."""
    before = []
    for _ in range(limit):
        msg = recv(ws)
        if pred(msg):
            return msg, before
        before.append(msg)
    raise AssertionError(f"no matching message in {limit}: {before[-5:]}")


_n = [0]


def sync_point(ws) -> list[dict]:
    """Send a ping and return every message that arrived before its pong."""
    _n[0] += 1
    token = f"sync-{_n[0]}"
    send(ws, op="ping", id=token)
    _, before = recv_until(ws, lambda m: m.get("op") == "pong" and m.get("id") == token)
    return before
