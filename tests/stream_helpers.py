"""Helpers for the stream tests: a real WebSocket client (websockets' sync API) on /ws."""

from __future__ import annotations

import base64
import contextlib
import json
import os
import socket
import struct

from websockets.sync.client import connect

__all__ = ["ws_url", "open_ws", "send", "recv", "recv_until", "sync_point", "Cutover"]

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


def raw_ws(url: str, path: str = "/ws") -> socket.socket:
    """A WebSocket opened by hand on a plain socket (so the test decides when it reads)."""
    host, port = url.removeprefix("http://").split(":")
    s = socket.create_connection((host, int(port)), timeout=60)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET {path} HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\n"
               f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
               "Sec-WebSocket-Version: 13\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        head += s.recv(1)
    assert head.startswith(b"HTTP/1.1 101"), head
    return s


def masked_text(text: str) -> bytes:
    """One masked client text frame (RFC 6455 section 5.2) carrying ``text``."""
    return _masked(0x1, text.encode())


def masked_close(payload: bytes) -> bytes:
    """One masked client close frame carrying ``payload`` (a status code, maybe a reason):
    a client's answer to the server's close, after which the server ends the connection
    at once (without it, uvicorn waits 10 s for the answer before it closes the socket)."""
    return _masked(0x8, payload)


def _masked(opcode: int, payload: bytes) -> bytes:
    mask = os.urandom(4)
    n = len(payload)
    if n < 126:
        head = bytes([0x80 | opcode, 0x80 | n])
    elif n < 65536:
        head = bytes([0x80 | opcode, 0x80 | 126]) + struct.pack("!H", n)
    else:
        head = bytes([0x80 | opcode, 0x80 | 127]) + struct.pack("!Q", n)
    return head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload))


class Cutover:
    """A TCP proxy on 127.0.0.1 (threads) in front of a server, to drop and redirect a
    client's connections: ``cut()`` closes every connection through it, ``refuse`` makes
    it close each new connection at once (a handshake cut short, as a proxy whose backend
    is down), and ``target`` (a port) may change between connections."""

    def __init__(self, target: int):
        import threading

        self.target, self.refuse = target, False
        self._lsock = socket.create_server(("127.0.0.1", 0))
        self.port = self._lsock.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}"
        self._conns: list[socket.socket] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        import threading

        while True:
            try:
                client, _ = self._lsock.accept()
            except OSError:
                return
            if self.refuse:
                client.close()
                continue
            try:
                upstream = socket.create_connection(("127.0.0.1", self.target), timeout=5)
            except OSError:
                client.close()
                continue
            with self._lock:
                self._conns += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    @staticmethod
    def _pipe(a: socket.socket, b: socket.socket) -> None:
        try:
            while data := a.recv(65536):
                b.sendall(data)
        except OSError:
            pass
        for s in (a, b):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)

    def cut(self) -> None:
        with self._lock:
            conns, self._conns = self._conns, []
        for s in conns:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()

    def close(self) -> None:
        self.cut()
        self._lsock.close()
