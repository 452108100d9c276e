"""Helpers for the REST API tests (no fixtures: the test modules import what they need).

* :func:`make_client` -- an in-process client on the ASGI app (Starlette's ``TestClient``,
  an ``httpx.Client``; server exceptions come back as 500 responses, as from a real server).
* :func:`running_server` -- the real service, ``python -m framegraph serve``, as a
  subprocess on a free loopback port; it never outlives the ``with`` block
  (:class:`ServerLaunch`: several launched at once, to start side by side).
* :func:`expect_error`, :func:`npy_body`, :func:`npy_array` -- small assertion and .npy
  helpers.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import socket
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
from fastapi.routing import APIRoute
from scipy.spatial.transform import Rotation, Slerp

with warnings.catch_warnings():
    # Starlette asks for the ``httpx2`` package; plain httpx works and is what we have.
    warnings.simplefilter("ignore")
    from starlette.testclient import TestClient

from framegraph_service import Settings, create_app

__all__ = ["REPO", "NPY", "make_client", "running_server", "server_process", "ServerLaunch",
           "expect_error", "npy_body", "npy_array", "free_port", "rigid_matrix", "quat_body",
           "interpolated", "tf_msg", "flat_routes"]

REPO = Path(__file__).resolve().parent.parent
NPY = "application/x-npy"
SERVER_START_TIMEOUT = 20.0
SERVER_STOP_TIMEOUT = 10.0


def make_client(settings: Settings | None = None, *, graph=None, **overrides) -> TestClient:
    """A client on ``create_app(settings)``; ``Settings(store=":memory:", **overrides)`` if omitted.

    Use it as a context manager (``with make_client() as c:``) so the app's lifespan runs.
    """
    if settings is None:
        settings = Settings(store=":memory:", **overrides)
    elif overrides:
        settings = settings.model_copy(update=overrides)
    app = create_app(settings, graph=graph)
    return TestClient(app, base_url="http://test", raise_server_exceptions=False)


def expect_error(response: httpx.Response, status: int, code: str) -> dict:
    """Assert the ``{"error": {"code", "message", ...}}`` shape, status and code; return it."""
    assert response.status_code == status, (response.status_code, response.text)
    assert response.headers["content-type"].startswith("application/json"), response.headers
    body = response.json()
    assert set(body) == {"error"}, body
    err = body["error"]
    assert err["code"] == code, err
    assert isinstance(err["message"], str) and err["message"], err
    return err


def npy_body(arr) -> bytes:
    """``arr`` as the bytes of a .npy file (no pickles)."""
    buf = io.BytesIO()
    np.save(buf, np.asarray(arr), allow_pickle=False)
    return buf.getvalue()


def npy_array(content: bytes) -> np.ndarray:
    """Parse a .npy response body (pickles refused)."""
    return np.load(io.BytesIO(content), allow_pickle=False)


# ----------------------------------------------------------------------------- real server
def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return str(value)


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """Linux: the server gets SIGTERM if the test process dies without cleaning up."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:
        pass


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=SERVER_STOP_TIMEOUT)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=SERVER_STOP_TIMEOUT)


def _wait_healthy(proc: subprocess.Popen, url: str, log: Path) -> bool:
    """True once GET /health answers 200; False if the process died (e.g. port taken)."""
    deadline = time.monotonic() + SERVER_START_TIMEOUT
    # one client for every probe: each httpx.get() builds a client (its TLS context: ~30 ms
    # of CPU), which a 2-core machine takes from the server that is starting
    with httpx.Client(timeout=1.0) as client:
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                return False
            try:
                if client.get(f"{url}/health").status_code == 200:
                    return True
            except httpx.TransportError:
                pass
            time.sleep(0.05)
    _stop(proc)
    raise TimeoutError(f"the server at {url} did not answer /health within "
                       f"{SERVER_START_TIMEOUT} s; its log:\n{log.read_text()}")


class ServerLaunch:
    """``python -m framegraph serve`` on 127.0.0.1, launched when this is made; entering
    it waits for ``/health`` and gives ``(process, base_url)``, leaving it stops the
    process. Launch several before entering any and they start side by side (a start is
    ~1.3 s, mostly imports). Arguments as for :func:`server_process`. Leave it even if
    it was never entered (an ``ExitStack.push(launch.__exit__)``): that stops it too.
    """

    def __init__(self, tmp_path: Path, *, store: str | Path | None = None,
                 args: tuple[str, ...] = (), log_level: str = "warning", **settings):
        # (a redis:// URL stays a string: Path() would fold its '//')
        self._store = str(store) if store is not None else str(Path(tmp_path) / "framegraph.db")
        self._demo = bool(settings.pop("demo", False))
        env = {k: v for k, v in os.environ.items() if not k.startswith("FRAMEGRAPH_")}
        env.update({f"FRAMEGRAPH_{k.upper()}": _env_value(v) for k, v in settings.items()})
        env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(
            os.pathsep)
        env["PYTHONUNBUFFERED"] = "1"
        self._env, self._args, self._log_level = env, tuple(args), log_level
        Path(tmp_path).mkdir(parents=True, exist_ok=True)
        self._log = Path(tmp_path) / f"server-{os.getpid()}-{time.monotonic_ns()}.log"
        self._attempts = 0
        self.proc: subprocess.Popen | None = None
        self.url = ""
        self._launch()

    def _launch(self) -> None:
        self._attempts += 1
        port = free_port()
        cmd = [sys.executable, "-m", "framegraph", "serve", "--host", "127.0.0.1",
               "--port", str(port), "--store", self._store, "--log-level", self._log_level]
        if self._demo:
            cmd.append("--demo")
        cmd += list(self._args)
        self.url = f"http://127.0.0.1:{port}"
        with open(self._log, "wb") as out:
            self.proc = subprocess.Popen(
                cmd, cwd=str(REPO), env=self._env, stdin=subprocess.DEVNULL, stdout=out,
                stderr=subprocess.STDOUT,
                preexec_fn=_die_with_parent if sys.platform == "linux" else None)

    def __enter__(self) -> tuple[subprocess.Popen, str]:
        while True:  # a free port may be taken between the probe and the bind
            if _wait_healthy(self.proc, self.url, self._log):
                return self.proc, self.url
            text = self._log.read_text(errors="replace")
            if "address already in use" not in text.lower():
                raise RuntimeError(f"the server exited with status {self.proc.returncode} "
                                   f"before answering /health; its log:\n{text}")
            if self._attempts >= 3:
                raise RuntimeError("could not find a free port for the server in 3 attempts")
            self._launch()

    def __exit__(self, *exc) -> None:
        if self.proc is not None:
            _stop(self.proc)


@contextlib.contextmanager
def server_process(tmp_path: Path, *, store: str | Path | None = None,
                   args: tuple[str, ...] = (), log_level: str = "warning",
                   **settings) -> Iterator[tuple[subprocess.Popen, str]]:
    """Run ``python -m framegraph serve`` on 127.0.0.1; yield ``(process, base_url)``.

    ``store`` defaults to ``tmp_path / "framegraph.db"``; ``demo=True`` passes ``--demo``;
    ``args`` are more ``serve`` arguments (e.g. ``("--demo", "lab")``), ``log_level`` its
    ``--log-level``; every other keyword becomes a ``FRAMEGRAPH_<NAME>`` environment
    variable. The server
    is terminated (killed after a timeout) when the block ends, however it ends; a test
    may kill it itself first (SIGKILL for durability tests).
    """
    launch = ServerLaunch(tmp_path, store=store, args=args, log_level=log_level, **settings)
    try:
        yield launch.__enter__()
    finally:
        launch.__exit__()


@contextlib.contextmanager
def running_server(tmp_path: Path, *, store: str | Path | None = None,
                   args: tuple[str, ...] = (), log_level: str = "warning",
                   **settings) -> Iterator[str]:
    """:func:`server_process`, yielding only the base URL."""
    with server_process(tmp_path, store=store, args=args, log_level=log_level,
                        **settings) as (_proc, url):
        yield url


# ----------------------------------------------------------------------------- expected values
def rigid_matrix(R, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    """``[R t; 0 1]`` built with numpy (for expected values computed independently)."""
    m = np.eye(4)
    m[:3, :3] = np.asarray(R, dtype=float)
    m[:3, 3] = np.asarray(t, dtype=float)
    return m


def quat_body(q) -> dict:
    """A quaternion ``[x, y, z, w]`` as the wire's named fields."""
    x, y, z, w = (float(v) for v in q)
    return {"x": x, "y": y, "z": z, "w": w}


def interpolated(stamps, rotations, translations, t) -> np.ndarray:
    """The expected sample at ``t``: scipy's slerp of the rotations, lerp of the translations."""
    rot = Slerp(stamps, Rotation.concatenate(rotations))([t])[0]
    tr = [np.interp(t, stamps, np.asarray(translations, dtype=float)[:, i]) for i in range(3)]
    return rigid_matrix(rot.as_matrix(), tr)


def tf_msg(parent: str, child: str, t, q, stamp: dict) -> dict:
    """A geometry_msgs/TransformStamped (rosbridge JSON) for a /tf message."""
    return {"header": {"stamp": stamp, "frame_id": parent}, "child_frame_id": child,
            "transform": {"translation": dict(zip("xyz", map(float, t), strict=True)),
                          "rotation": quat_body(q)}}


def flat_routes(routes) -> Iterator[APIRoute]:
    """APIRoutes of an app, also through the wrappers newer FastAPI puts round routers."""
    for r in routes:
        inner = getattr(r, "original_router", None)
        if inner is not None:
            yield from flat_routes(inner.routes)
        elif isinstance(r, APIRoute):
            yield r
