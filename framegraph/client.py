"""Python clients of the framegraph REST service, mirroring :class:`~framegraph.FrameGraph`.

:class:`Client` (on :class:`httpx.Client`) and :class:`AsyncClient` (on
:class:`httpx.AsyncClient`) have the same methods as the in-process graph and return the
library's own types (:class:`~framegraph.graph.LookupResult`,
:class:`~framegraph.graph.EdgeInfo`, :class:`~framegraph.graph.FrameInfo`,
:class:`~framegraph.camera.Projection`, :class:`~framegraph.camera.Rays`,
:class:`~framegraph.camera.PlaneHits`, :class:`~framegraph.consistency.LoopReport`),
so code can switch between a local graph and the service.

How it is built: every method only *describes* its request (a :class:`_Request`: method,
path, query, body and the function that turns the answer into the result); a sync or an
async executor sends the description, so the two clients share all request building and
response parsing.

Arrays with more than ``npy_threshold`` rows travel as ``application/x-npy`` (both ways;
the frame names and time go into the query string); smaller ones as JSON. Errors the
service answers (``{"error": {"code", "message", ...}}``) are raised as the library's
exception for the code (:func:`~framegraph.errors.error_from_code`), so ``except
FrameNotFoundError`` works the same against a local graph and the service. A refused
connection or a timeout raises :class:`~framegraph.errors.ServiceUnavailableError`
naming the URL.

Examples
--------
>>> from framegraph import Transform
>>> from framegraph.client import Client
>>> with Client("http://127.0.0.1:8000") as c:        # doctest: +SKIP
...     c.set_transform("world", "robot", Transform.from_translation([1, 0, 0]))
...     c.lookup("robot", "world").transform.translation
array([-1.,  0.,  0.])
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import httpx

from ._client_ops import NPY, _Operations, _Request

if TYPE_CHECKING:
    from ._async_client import AsyncClient

__all__ = ["Client", "AsyncClient", "NPY"]


def __getattr__(name: str):
    """``AsyncClient`` loads on first use: the command line's start never needs it."""
    if name == "AsyncClient":
        from ._async_client import AsyncClient

        return AsyncClient
    raise AttributeError(f"module 'framegraph.client' has no attribute {name!r}")


# ============================================================================ executors
class Client(_Operations):
    """A synchronous client of the framegraph service, with the methods of ``FrameGraph``.

    Parameters
    ----------
    base_url : str
        The service, e.g. ``"http://127.0.0.1:8000"`` (a path prefix is kept).
    token : str, optional
        Bearer token, sent as ``Authorization: Bearer <token>`` on every request.
    timeout : float
        Seconds per request (connect, read, write); ``lookup(wait=w)`` adds ``w``.
    npy_threshold : int
        Arrays with more rows than this travel as ``application/x-npy`` instead of JSON.
    transport : httpx.BaseTransport, optional
        For tests and special set-ups (e.g. ``httpx.MockTransport``).

    Raises
    ------
    ServiceUnavailableError
        From any method, when the service cannot be reached or does not answer in time.
    FrameGraphError
        The subclass for the service's error code (``FrameNotFoundError``, ...).

    Examples
    --------
    >>> from framegraph import Transform
    >>> from framegraph.client import Client
    >>> with Client("http://127.0.0.1:8000", token="s3cret") as c:     # doctest: +SKIP
    ...     c.set_transform("world", "robot", Transform.from_translation([1, 0, 0]))
    ...     c.transform_points("world", "robot", [[0.0, 0.0, 0.0]])
    True
    array([[1., 0., 0.]])
    """

    def __init__(self, base_url: str, token: str | None = None, timeout: float = 10.0,
                 npy_threshold: int = 10_000, transport: httpx.BaseTransport | None = None):
        super().__init__(base_url, token, timeout, npy_threshold)
        self._http = httpx.Client(base_url=self.base_url, headers=self._headers,
                                  timeout=self.timeout, transport=transport,
                                  verify=self._verify)

    def _send(self, req: _Request):
        try:
            resp = self._http.request(req.method, req.path, **self._request_kwargs(req))
        except httpx.TransportError as exc:
            raise self._unavailable(req, exc) from exc
        return self._finish(req, resp)

    def stream(self, *, window: int = 256, reconnect: bool = True):
        """A :class:`~framegraph.stream.Stream` on the service's ``/ws`` (publish with
        durable acks, lookups and changes as iterators); use it as a context manager."""
        from .stream import Stream

        auth = self._headers.get("Authorization", b"")
        auth = auth.decode() if isinstance(auth, bytes) else auth
        token = auth[len("Bearer "):] or None
        return Stream(self.base_url, token, self.timeout, window=window, reconnect=reconnect)

    def close(self) -> None:
        """Close the connections (also done by ``with Client(...) as c:``)."""
        self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Client({self.base_url!r})"
