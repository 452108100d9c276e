"""Shared by the lab examples: a lab service to talk to, and the ``name = value`` printer.

Each lab example takes ``--url`` (a service started with ``framegraph serve --demo lab
--no-motion``) and ``--token``; without ``--url`` it starts such a service itself on a free
loopback port (in memory, nothing kept) and stops it at the end.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import socket
import subprocess
import sys
import time

import httpx
import numpy as np


def show(name, value, precision: int = 6) -> None:
    """Print ``name = value`` (numpy's array format, ``precision`` decimals)."""
    value = np.round(np.asarray(value, dtype=float), precision + 3) + 0.0  # no "-0.000000"
    text = np.array2string(value, precision=precision, floatmode="fixed", separator=", ",
                           prefix=f"{name} = ", max_line_width=100)
    print(f"{name} = {text}")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def lab_service(description: str):
    """Parse ``--url``/``--token``; yield ``(url, token)`` of a lab service."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--url", help="a running lab service (framegraph serve --demo lab "
                        "--no-motion); default: start one for this run")
    parser.add_argument("--token", default=os.environ.get("FRAMEGRAPH_TOKEN"),
                        help="bearer token (default $FRAMEGRAPH_TOKEN)")
    args = parser.parse_args()
    if args.url:
        yield args.url.rstrip("/"), args.token
        return
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
    cmd = [sys.executable, "-m", "framegraph", "serve", "--demo", "lab", "--no-motion",
           "--store", ":memory:", "--host", "127.0.0.1", "--port", str(port),
           "--log-level", "warning"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30
        while True:
            if proc.poll() is not None:
                sys.exit(f"the lab service did not start: {proc.stderr.read().decode()}")
            with contextlib.suppress(httpx.TransportError):
                if httpx.get(f"{url}/health", timeout=1).status_code == 200:
                    break
            if time.monotonic() > deadline:
                sys.exit("the lab service did not answer /health within 30 s")
            time.sleep(0.05)
        yield url, None
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
