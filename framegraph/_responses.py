"""Reading a service answer's JSON body (shared by the client's operations and mixins)."""

from __future__ import annotations

import httpx

from .errors import ServiceUnavailableError

__all__ = ["json_of"]


def json_of(resp: httpx.Response):
    """The JSON body of ``resp``; ServiceUnavailableError when it is not JSON."""
    try:
        return resp.json()
    except ValueError:
        raise ServiceUnavailableError(
            f"{resp.request.url} answered HTTP {resp.status_code} with a body that is not "
            "JSON: is this a framegraph service?", url=str(resp.request.url)) from None
