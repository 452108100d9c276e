"""The asyncio client (re-exported by :mod:`framegraph.client`).

Its methods are made from the shared operations of :mod:`framegraph._client_ops`, one
coroutine each. Type checkers read ``_async_client.pyi`` next to this file, which declares
every method as ``async def`` with the operation's signature; ``python -m
framegraph._async_stub`` writes it and ``tests/test_typing.py`` checks it is current.
"""

from __future__ import annotations

import functools

import httpx

from ._client_ops import _OPERATIONS, _Operations, _Request

__all__ = ["AsyncClient"]


class AsyncClient(_Operations):
    """The asyncio client: the methods of :class:`Client`, as coroutines.

    Parameters are those of :class:`Client` (``transport`` is an
    ``httpx.AsyncBaseTransport``).

    Examples
    --------
    >>> import asyncio
    >>> from framegraph.client import AsyncClient
    >>> async def main():
    ...     async with AsyncClient("http://127.0.0.1:8000") as c:
    ...         return await asyncio.gather(*(c.lookup("A", f) for f in ("B", "C", "E")))
    >>> [r.path[-1] for r in asyncio.run(main())]            # doctest: +SKIP
    ['B', 'C', 'E']
    """

    def __init__(self, base_url: str, token: str | None = None, timeout: float = 10.0,
                 npy_threshold: int = 10_000,
                 transport: httpx.AsyncBaseTransport | None = None):
        super().__init__(base_url, token, timeout, npy_threshold)
        self._http = httpx.AsyncClient(base_url=self.base_url, headers=self._headers,
                                       timeout=self.timeout, transport=transport,
                                       verify=self._verify)

    async def _send(self, req: _Request):
        try:
            resp = await self._http.request(req.method, req.path, **self._request_kwargs(req))
        except httpx.TransportError as exc:
            raise self._unavailable(req, exc) from exc
        return self._finish(req, resp)

    def stream(self, *, window: int = 256, reconnect: bool = True):
        """An :class:`~framegraph.stream.AsyncStream` on ``/ws``: ``async with c.stream() as s``
        (``reconnect``: renew the subscriptions after a dropped connection)."""
        from .stream import AsyncStream

        auth = self._headers.get("Authorization", b"")
        auth = auth.decode() if isinstance(auth, bytes) else auth
        token = auth[len("Bearer "):] or None
        return AsyncStream(self.base_url, token, self.timeout, window=window,
                           reconnect=reconnect)

    async def aclose(self) -> None:
        """Close the connections (also done by ``async with AsyncClient(...) as c:``)."""
        await self._http.aclose()

    close = aclose

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc) -> None:
        await self.aclose()

    def __repr__(self) -> str:
        return f"AsyncClient({self.base_url!r})"


def _coroutine(fn):
    """The async form of an operation: request building errors surface on ``await``."""

    @functools.wraps(fn)
    async def method(self, *args, **kwargs):
        return await fn(self, *args, **kwargs)

    return method


for _name in _OPERATIONS:
    setattr(AsyncClient, _name, _coroutine(getattr(_Operations, _name)))
del _name
