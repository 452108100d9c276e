"""The requests of the framegraph clients, written once (:mod:`framegraph.client` has the
clients and the full story).

Every method of :class:`_Operations` only *describes* its request (a :class:`_Request`:
method, path, query, body and the function that turns the answer into the result); the
sync :class:`~framegraph.client.Client` and the async
:class:`~framegraph.client.AsyncClient` send the description, so the two share all request
building and response parsing.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any
from urllib.parse import quote

import httpx
import numpy as np

from ._geometry_client import GEOMETRY_OPERATIONS, GeometryOperations
from ._requests import (
    _JSON,
    NPY,
    _json,
    _json_body,
    _names,
    _opt_float,
    _params,
    _Request,
)
from ._robot_client import ROBOT_OPERATIONS, RobotOperations
from ._writes import Item, parse_items
from .consistency import LoopReport
from .errors import (
    FrameGraphError,
    InvalidInputError,
    ServiceUnavailableError,
    error_from_code,
)
from .names import normalize_frame_name
from .records import EdgeInfo, EdgeRole, FrameInfo, FrameKind, LookupResult
from .records import frame_kind as _frame_kind
from .stamps import ros_time, to_ns
from .transform import Transform, TransformKind
from .wire import transform_to_wire

__all__ = ["NPY", "_Operations", "_Request", "_OPERATIONS"]

def _frame_path(prefix: str, name) -> str:
    """``/frames/<name>`` with each segment quoted (``.`` and ``..`` too: never resolved)."""
    name = normalize_frame_name(name)
    segments = ["%2E" * len(s) if s in (".", "..") else quote(s, safe="")
                for s in name.split("/")]
    return prefix + "/".join(segments)


# ============================================================================ answers
def _transform(matrix, kind) -> Transform:
    m = np.array(matrix, dtype=np.float64)
    if m.shape not in ((4, 4), (3, 4)):
        raise ServiceUnavailableError(f"the service sent a matrix of shape {m.shape}")
    # exactly what the service computed (it validated and composed it): no re-inference
    return Transform._trusted(m, TransformKind(kind))


def _time_ns(d: dict, key: str = "time"):
    """The exact ``<key>_ns`` of an answer (its float twin if an older service sent none)."""
    ns = d.get(f"{key}_ns")
    if ns is None and d.get(key) is not None:
        ns = to_ns(d[key])
    return ns


def _lookup(d: dict) -> LookupResult:
    return LookupResult(_transform(d["matrix"], d["kind"]), d["target"], d["source"],
                        tuple(d["path"]), _time_ns(d))


def _frame(d: dict) -> FrameInfo:
    return FrameInfo(d["name"], FrameKind(d["kind"]), tuple(d["parents"]),
                     tuple(d["children"]), d.get("description"), d.get("parent"))


def _edge(d: dict) -> EdgeInfo:
    T = None if d.get("matrix") is None else _transform(d["matrix"], d["kind"])
    return EdgeInfo(d["parent"], d["child"], T, d["static"], d["samples"],
                    _time_ns(d, "first_stamp"), _time_ns(d, "last_stamp"), d["ttl"],
                    math.inf if d["age"] is None and not d["static"] and T is not None
                    else d["age"], d["stale"], EdgeRole(d.get("role") or "tree"))


def _loop(d: dict) -> LoopReport:
    return LoopReport(d["parent"], d["child"], tuple(d["frames"]),
                      None if d.get("tree_path") is None else tuple(d["tree_path"]),
                      d["translation_error"], d["rotation_error_deg"], d["matrix_error"],
                      _time_ns(d), d["error"])


def _item_body(it: Item) -> dict:
    """One parsed edge write as the service's JSON (stamps exact, as ``{sec, nanosec}``)."""
    return {"parent": it.parent, "child": it.child, **transform_to_wire(it.T),
            "stamp": None if it.stamp_ns is None else ros_time(it.stamp_ns), "ttl": it.ttl,
            "reparent": bool(it.reparent), "replace": bool(it.replace),
            "role": None if it.role is None else it.role.value}


def _created(resp: httpx.Response) -> bool:
    return resp.status_code == 201


def _none(resp: httpx.Response) -> None:
    return None


def _error(resp: httpx.Response) -> FrameGraphError:
    """The library exception for an error answer (or a plain one if it is not ours)."""
    url = str(resp.request.url)
    try:
        err = resp.json()["error"]
        code, message = str(err["code"]), str(err["message"])
    except (ValueError, KeyError, TypeError):
        text = resp.text[:200].strip()
        if resp.status_code in (502, 503, 504):
            return ServiceUnavailableError(
                f"{url} answered HTTP {resp.status_code}: the framegraph service is not "
                f"available ({text or 'no body'})", url=url, status=resp.status_code)
        return FrameGraphError(f"{resp.request.method} {url} failed with HTTP "
                               f"{resp.status_code}: {text or 'no body'}",
                               status=resp.status_code, url=url)
    details = {k: v for k, v in err.items() if k not in ("code", "message")}
    exc = error_from_code(code, message, **details)
    if type(exc) is FrameGraphError:
        exc.code = code  # a code the library has no class for ("not_found", "internal")
    return exc


# ============================================================================ operations
_OPERATIONS: list[str] = []


def _operation(fn):
    """Register a public method: it builds a :class:`_Request` and hands it to ``_send``."""
    _OPERATIONS.append(fn.__name__)
    return fn


_OPERATIONS.extend(ROBOT_OPERATIONS)  # robots: framegraph/_robot_client.py
_OPERATIONS.extend(GEOMETRY_OPERATIONS)  # points, planes, pixels: framegraph/_geometry_client.py


class _Operations(GeometryOperations, RobotOperations):
    """The methods, written once: each builds a request; ``_send`` runs it (sync or async)."""

    _request = _Request  # for the operations of the mixins

    def __init__(self, base_url: str, token: str | None, timeout: float,
                 npy_threshold: int):
        self.base_url = str(base_url).rstrip("/")
        self.timeout = float(timeout)
        self.npy_threshold = int(npy_threshold)
        # a plain-HTTP service needs no TLS context, whose CA bundle costs ~50 ms at each
        # start of a client (the requests go only to base_url, and redirects are not
        # followed); an https URL verifies certificates as usual
        self._verify = not self.base_url.lower().startswith("http://")
        self._headers = {"User-Agent": "framegraph-client", "Accept": _JSON}
        if token:
            # bytes: httpx encodes str header values as ASCII, and a token may be any UTF-8
            self._headers["Authorization"] = f"Bearer {token}".encode()

    def _send(self, req: _Request):  # pragma: no cover - provided by the executors
        raise NotImplementedError

    # -- executor helpers --------------------------------------------------------------
    def _request_kwargs(self, req: _Request) -> dict[str, Any]:
        headers = {"Accept": req.accept}
        if req.content_type is not None:
            headers["Content-Type"] = req.content_type
        kw: dict[str, Any] = {"params": req.params, "headers": headers}
        if req.body is not None:
            kw["content"] = req.body
        if req.extra_timeout:
            kw["timeout"] = self.timeout + req.extra_timeout
        return kw

    def _finish(self, req: _Request, resp: httpx.Response):
        if resp.status_code >= 400:
            raise _error(resp)
        return req.parse(resp)

    def _unavailable(self, req: _Request, exc: Exception) -> ServiceUnavailableError:
        url = f"{self.base_url}{req.path}"
        what = (f"timed out after {self.timeout + req.extra_timeout:g} s"
                if isinstance(exc, httpx.TimeoutException) else "could not connect")
        return ServiceUnavailableError(
            f"framegraph service at {self.base_url} is unavailable: {req.method} {url} "
            f"{what} ({type(exc).__name__}: {exc})", url=url)

    # -- writes --------------------------------------------------------------------------
    @_operation
    def set_transform(self, parent: str, child: str, transform, stamp=None, *,
                      ttl: float | None = None, reparent: bool = False, role=None,
                      replace: bool = False, stamp_ns: int | None = None) -> bool:
        """Set ``T_parent_child``: static when ``stamp`` is None, else add a sample.

        Parameters
        ----------
        parent, child : str
            Frame names (created by the service if unknown).
        transform : Transform or array_like (4, 4) / (3, 4)
            Maps child coordinates to parent coordinates; sent as ``{"matrix", "kind"}``.
        stamp : float or dict, optional
            Seconds (or ``{"sec", "nanosec"}``; ``stamp_ns``: integer nanoseconds); given,
            the edge is dynamic and this is one sample of it. Sent exactly.
        ttl : float, optional
            Time-to-live of a dynamic edge (seconds on the service clock).
        reparent, role, replace
            As :meth:`FrameGraph.set_transform`.

        Returns
        -------
        bool
            True when the edge is new (HTTP 201), False when replaced (200).

        Examples
        --------
        >>> c.set_transform("world", "robot", Transform.from_translation([1, 0, 0]))
        ... # doctest: +SKIP
        True
        """
        (it,) = parse_items([{"parent": parent, "child": child, "transform": transform,
                              "stamp": stamp, "stamp_ns": stamp_ns, "ttl": ttl, "role": role}],
                            reparent, replace)
        return self._send(_Request("PUT", "/transforms", _created,
                                   body=_json_body(_item_body(it)), content_type=_JSON))

    @_operation
    def set_transforms(self, items: Iterable, *, reparent: bool = False,
                       replace: bool = False) -> list[bool]:
        """Apply many edge updates atomically (all or none) in one request.

        ``items`` are what :meth:`FrameGraph.set_transforms` accepts: tuples ``(parent,
        child, transform[, stamp[, ttl]])`` or dicts with those keys (a dict's
        ``"reparent"`` overrides the keyword for that item). Returns, per item,
        whether its edge is new. The service refuses batches above its ``max_batch``.

        Examples
        --------
        >>> c.set_transforms([("world", "a", np.eye(4)), ("a", "b", np.eye(4), 1.5)])
        ... # doctest: +SKIP
        [True, True]
        """
        body = {"transforms": [_item_body(it) for it in parse_items(items, reparent, replace)]}
        return self._send(_Request(
            "POST", "/transforms/batch", lambda r: [bool(c) for c in _json(r)["created"]],
            body=_json_body(body), content_type=_JSON))

    @_operation
    def clear_dynamic(self) -> None:
        """Empty every dynamic edge's history (``DELETE /transforms?dynamic=true``)."""
        return self._send(_Request("DELETE", "/transforms", _none,
                                   params={"dynamic": "true"}))

    @_operation
    def remove_transform(self, parent: str, child: str) -> None:
        """Remove the edge ``parent -> child`` (:class:`EdgeNotFoundError` if absent)."""
        parent, child = _names((parent, "parent"), (child, "child"))
        return self._send(_Request("DELETE", "/transforms", _none,
                                   params=_params(parent=parent, child=child)))

    @_operation
    def add_frame(self, name: str, kind: str | FrameKind = FrameKind.SPATIAL,
                  description: str | None = None) -> bool:
        """Create a frame (True) or replace its kind and description (False).

        Examples
        --------
        >>> c.add_frame("cam0/image", "image", "the left camera")   # doctest: +SKIP
        True
        """
        body = {"kind": _frame_kind(kind).value, "description": description}
        return self._send(_Request("PUT", _frame_path("/frames/", name), _created,
                                   body=_json_body(body), content_type=_JSON))

    @_operation
    def remove_frame(self, name: str) -> None:
        """Remove a frame and every edge touching it."""
        return self._send(_Request("DELETE", _frame_path("/frames/", name), _none))

    # -- inspection ----------------------------------------------------------------------
    @_operation
    def frames(self) -> list[FrameInfo]:
        """Every frame, sorted by name."""
        return self._send(_Request("GET", "/frames",
                                   lambda r: [_frame(f) for f in _json(r)["frames"]]))

    @_operation
    def frame(self, name: str) -> FrameInfo:
        """One frame (:class:`FrameNotFoundError` if unknown)."""
        return self._send(_Request("GET", _frame_path("/frames/", name),
                                   lambda r: _frame(_json(r))))

    @_operation
    def frames_raw(self) -> list[dict]:
        """Every frame as the service's JSON objects (``name, kind, parents, ...``)."""
        return self._send(_Request("GET", "/frames", lambda r: _json(r)["frames"]))

    @_operation
    def edges(self) -> list[EdgeInfo]:
        """Every edge, sorted by ``(parent, child)``; ``age`` is on the service clock."""
        return self._send(_Request("GET", "/transforms",
                                   lambda r: [_edge(e) for e in _json(r)["transforms"]]))

    @_operation
    def edge(self, parent: str, child: str) -> EdgeInfo:
        """One edge (:class:`EdgeNotFoundError` if there is none)."""
        parent, child = _names((parent, "parent"), (child, "child"))
        return self._send(_Request("GET", "/transforms", lambda r: _edge(_json(r)),
                                   params=_params(parent=parent, child=child)))

    @_operation
    def edges_raw(self) -> list[dict]:
        """Every edge as the service's JSON objects (``parent, child, matrix, kind, ...``)."""
        return self._send(_Request("GET", "/transforms", lambda r: _json(r)["transforms"]))

    @_operation
    def health(self) -> dict:
        """``{"status": "ok", "frames": n, "edges": m}``.

        Examples
        --------
        >>> Client("http://127.0.0.1:8000").health()       # doctest: +SKIP
        {'status': 'ok', 'frames': 8, 'edges': 7}
        """
        return self._send(_Request("GET", "/health", _json))

    @_operation
    def metrics(self) -> str:
        """The service's Prometheus metrics (``GET /metrics``), as the exposition text."""
        return self._send(_Request("GET", "/metrics", lambda r: r.text, accept="text/plain"))

    # -- lookups -------------------------------------------------------------------------
    @_operation
    def lookup(self, target: str, source: str, time: float | None = None, *,
               wait: float | None = None, path=None, time_ns: int | None = None
               ) -> LookupResult:
        """``T_target_source`` at ``time`` (None: the latest common time of the path).

        Parameters
        ----------
        target, source : str
            The answer maps coordinates in ``source`` to ``target``.
        time : float, optional
            Seconds.
        wait : float, optional
            Seconds the service waits for missing frames or data before answering (the
            request timeout is extended by as much).
        path : sequence of str, optional
            Walk exactly these frames (see :meth:`FrameGraph.lookup`).
        time_ns : int, optional
            The time as integer nanoseconds, exactly.

        Examples
        --------
        >>> res = c.lookup("A", "E")                          # doctest: +SKIP
        >>> res.path, res.transform.kind.value               # doctest: +SKIP
        (('A', 'B', 'C', 'D', 'E'), 'rigid')
        """
        target, source = _names((target, "target"), (source, "source"))
        wait = _opt_float(wait, "wait")
        if time is not None and time_ns is None:
            time_ns = to_ns(time, "time")
        if path is not None:
            if isinstance(path, str):
                raise InvalidInputError("path must be a list of frame names", field="path")
            path = ",".join(_names(*((n, f"path[{i}]") for i, n in enumerate(path))))
        return self._send(_Request(
            "GET", "/lookup", lambda r: _lookup(_json(r)),
            params=_params(target=target, source=source, time_ns=time_ns, wait=wait,
                           path=path), extra_timeout=max(wait or 0.0, 0.0)))

    @_operation
    def lookup_at(self, target: str, target_time: float, source: str, source_time: float,
                  fixed: str) -> LookupResult:
        """The source at ``source_time`` seen from the target at ``target_time``, via ``fixed``."""
        fixed, target, source = _names((fixed, "fixed"), (target, "target"),
                                       (source, "source"))
        return self._send(_Request(
            "GET", "/lookup_at", lambda r: _lookup(_json(r)),
            params=_params(target=target, target_time=_opt_float(target_time, "target_time"),
                           source=source, source_time=_opt_float(source_time, "source_time"),
                           fixed=fixed)))

    @_operation
    def check_consistency(self, time: float | None = None) -> list[LoopReport]:
        """Residuals of every independent loop (see :mod:`framegraph.consistency`).

        Examples
        --------
        >>> [r.translation_error for r in c.check_consistency()]   # doctest: +SKIP
        [0.0012]
        """
        return self._send(_Request("GET", "/consistency",
                                   lambda r: [_loop(d) for d in _json(r)["loops"]],
                                   params=_params(time=_opt_float(time, "time"))))
