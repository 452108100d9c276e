"""A real redis-server for the tests: on a free loopback port, in a temporary directory,
with the durable setting (``--appendonly yes --appendfsync always``).

Tests that need it call :func:`require_redis_server` first: it skips when the binary is
absent on a developer machine, and fails on CI (``CI`` set), where ``.ci/run`` installs it.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from api_helpers import _die_with_parent, free_port

__all__ = ["RedisServer", "redis_server", "require_redis_server"]

START_TIMEOUT = 20.0


def require_redis_server() -> str:
    """The path of redis-server; skip (or on CI fail) without it."""
    path = shutil.which("redis-server")
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("redis-server is not installed (.ci/run installs it)")
        pytest.skip("redis-server is not installed (apt-get install redis-server)")
    return path


class RedisServer:
    """One redis-server process on ``port`` with its data in ``directory``; restartable."""

    def __init__(self, directory: Path, port: int | None = None, *, durable: bool = True):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.port = port or free_port()
        self.proc: subprocess.Popen | None = None
        self.starts = 0
        self.durable = durable  # False: no append-only file (only an explicit SAVE keeps)

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> None:
        binary = require_redis_server()
        self.starts += 1
        log = open(self.directory / f"redis-{self.starts}.log", "wb")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [binary, "--port", str(self.port), "--bind", "127.0.0.1", "--dir",
             str(self.directory), "--appendonly", "yes" if self.durable else "no",
             "--appendfsync", "always",
             "--save", "", "--protected-mode", "no", "--daemonize", "no"],
            stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
            preexec_fn=_die_with_parent)
        log.close()
        deadline = time.monotonic() + START_TIMEOUT
        import redis

        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"redis-server exited with {self.proc.returncode}: "
                                   f"{self.log_text()}")
            with contextlib.suppress(redis.RedisError):
                r = redis.Redis(port=self.port, socket_timeout=1.0)
                try:
                    # loading the AOF answers LOADING errors until it is done
                    if r.ping() and r.info("persistence").get("loading") == 0:
                        return
                finally:
                    r.close()
            time.sleep(0.05)
        raise TimeoutError(f"redis-server did not answer within {START_TIMEOUT} s")

    def log_text(self) -> str:
        return (self.directory / f"redis-{self.starts}.log").read_text(errors="replace")

    def kill(self) -> None:
        """SIGKILL (no shutdown, no last save)."""
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=30)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.kill()

    def client(self):
        import redis

        return redis.Redis(port=self.port, socket_timeout=5.0)


@contextlib.contextmanager
def redis_server(directory: Path) -> Iterator[RedisServer]:
    """A started :class:`RedisServer`, stopped when the block ends."""
    server = RedisServer(directory)
    server.start()
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="module", autouse=True)
def short_follower_block():
    """Imported by a test module: its in-process followers block in XREAD for 0.1 s, not
    1 s (a store's close() waits for its follower to notice, ~1 s of teardown each)."""
    from framegraph.store import follower

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(follower, "BLOCK_MS", 100)
        yield
