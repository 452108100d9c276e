"""Lookup subscriptions: push ``GET /lookup`` answers when they change.

A :class:`LookupBoard` (one per service) groups subscriptions by ``(target, source,
path)``: after each loop pass in which the graph changed, every group is looked up once,
and each subscription decides from its thresholds and rate whether to push. What it
pushes goes to its connection's coalescing outbox (the newest value per subscription
replaces an unsent older one), so a slow reader never builds a queue.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections.abc import Callable

import numpy as np

from framegraph.errors import FrameGraphError, InvalidInputError
from framegraph.transform import TransformKind
from framegraph.wire import as_points_array, lookup_to_wire

from ..errors import exception_object

__all__ = ["LookupBoard", "LookupSub", "lookup_options"]


def _number(msg: dict, name: str, *, default=None, positive=False) -> float | None:
    value = msg.get(name, default)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(
            value) or value < 0 or (positive and value == 0):
        need = "> 0" if positive else ">= 0"
        raise InvalidInputError(f"{name} must be a finite number {need}; got {value!r}",
                                field=name)
    return float(value)


def lookup_options(msg: dict) -> dict:
    """``max_rate_hz``, ``min_translation``, ``min_rotation_deg`` of a subscribe message."""
    return {"max_rate_hz": _number(msg, "max_rate_hz", positive=True),
            "min_translation": _number(msg, "min_translation"),
            "min_rotation_deg": _number(msg, "min_rotation_deg")}


def _angle_deg(R0: np.ndarray, R1: np.ndarray) -> float:
    c = (float(np.einsum("ij,ij->", R0, R1)) - 1.0) / 2.0  # trace(R0^T R1)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


class LookupSub:
    """One subscription: a pair (or points in a frame) and when to push.

    ``deliver(text)`` hands a message to the connection (coalescing). ``render(res)``
    builds the message body fields for a result; None uses the shared lookup answer.
    """

    def __init__(self, sub_id, target: str, source: str, deliver: Callable[[str], None], *,
                 path=None, max_rate_hz=None, min_translation=None, min_rotation_deg=None,
                 points=None, op: str = "lookup"):
        self.id = sub_id
        self.key = (target, source, tuple(path) if path else None)
        self.deliver = deliver
        self.min_interval = 1.0 / max_rate_hz if max_rate_hz else 0.0
        self.thresholds = min_translation is not None or min_rotation_deg is not None
        self.min_translation = min_translation or 0.0
        self.min_rotation_deg = min_rotation_deg or 0.0
        self.points = None if points is None else as_points_array(points, "points", (3,))
        self.op = op
        self._id_json = json.dumps(sub_id)
        self.last = None          # the result last pushed (LookupResult), or None
        self.last_error = None    # (code, message) of the error last pushed
        self.last_push = -math.inf
        self.timer = None

    def wants(self, res) -> bool:
        """Whether ``res`` differs from what was pushed by more than the thresholds."""
        last = self.last
        if last is None:
            return True
        if res.path != last.path or res.kind is not last.kind:
            return True
        M0, M1 = last.matrix, res.matrix
        if not self.thresholds:
            return res.time != last.time or not np.array_equal(M0, M1)
        if float(np.linalg.norm(M1[:3, 3] - M0[:3, 3])) > self.min_translation:
            return True
        if res.kind is TransformKind.RIGID:
            return _angle_deg(M0[:3, :3], M1[:3, :3]) > self.min_rotation_deg
        return float(np.abs(M1 - M0).max()) > self.min_translation

    def message(self, res, shared: Callable[[], str]) -> str:
        if self.points is None:
            body = shared()  # '{"target": ...}' of the GET /lookup answer
            return f'{{"op":"{self.op}","id":{self._id_json},{body[1:]}'
        pts = res.transform.apply(self.points)
        return json.dumps({"op": "points", "id": self.id, "target": res.target,
                           "source": res.source, "time": res.time,
                           "points": np.asarray(pts, dtype=float).tolist()}, allow_nan=False,
                          separators=(",", ":"))

    def error_message(self, exc: FrameGraphError) -> str:
        return json.dumps({"op": "error", "id": self.id, "error": exception_object(exc)},
                          separators=(",", ":"))


class LookupBoard:
    """Every lookup subscription of the service, looked up once per group per change."""

    def __init__(self, graph, hub, loop_time: Callable[[], float] = time.monotonic):
        self.graph = graph
        self.hub = hub
        self._groups: dict[tuple, set[LookupSub]] = {}
        self._remove_tick = None
        self._now = loop_time

    def add(self, sub: LookupSub) -> None:
        """Register ``sub`` and push its first answer (or error) at once."""
        self._groups.setdefault(sub.key, set()).add(sub)
        if self._remove_tick is None:
            self._remove_tick = self.hub.on_tick(self._on_tick)
        self._evaluate(sub.key, [sub], first=True)

    def remove(self, sub: LookupSub) -> None:
        group = self._groups.get(sub.key)
        if group is not None:
            group.discard(sub)
            if not group:
                del self._groups[sub.key]
        if sub.timer is not None:
            sub.timer.cancel()
            sub.timer = None

    def __len__(self) -> int:
        return sum(len(g) for g in self._groups.values())

    def _on_tick(self, _version: int) -> None:
        for key, group in list(self._groups.items()):
            self._evaluate(key, [s for s in group if s.timer is None])

    def _lookup(self, key):
        target, source, path = key
        if path is None:
            return self.graph.lookup(target, source)
        return self.graph.lookup(target, source, path=list(path))

    def _evaluate(self, key, subs, first: bool = False) -> None:
        if not subs:
            return
        try:
            res = self._lookup(key)
        except FrameGraphError as exc:
            err = (exc.code, exc.message)
            for sub in subs:
                if first or sub.last_error != err:
                    sub.last, sub.last_error = None, err
                    sub.deliver(sub.error_message(exc))
            return
        except TypeError:  # a graph without path= lookups
            exc = InvalidInputError("this service does not support 'path' in lookups",
                                    field="lookup.path")
            for sub in subs:
                if sub.last_error is None:
                    sub.last_error = (exc.code, exc.message)
                    sub.deliver(sub.error_message(exc))
            return
        shared_text: list[str] = []

        def shared() -> str:
            if not shared_text:
                shared_text.append(json.dumps(lookup_to_wire(res), allow_nan=False,
                                              separators=(",", ":")))
            return shared_text[0]

        now = self._now()
        # without thresholds, whether a push is due depends only on what was pushed last,
        # and a group's subscriptions mostly pushed the same result: decide once for those
        same: dict[int, bool] = {}
        for sub in subs:
            if sub.thresholds:
                wanted = sub.wants(res)
            else:
                wanted = same.get(id(sub.last))
                if wanted is None:
                    wanted = same[id(sub.last)] = sub.wants(res)
            if not wanted:
                continue
            due = sub.last_push + sub.min_interval
            if now < due:  # too soon: push the newest value when the interval ends
                if sub.timer is None:
                    sub.timer = asyncio.get_running_loop().call_later(due - now, self._due, sub)
                continue
            try:
                text = sub.message(res, shared)
            except FrameGraphError as exc:
                text = sub.error_message(exc)
            sub.last, sub.last_error, sub.last_push = res, None, now
            sub.deliver(text)

    def _due(self, sub: LookupSub) -> None:
        sub.timer = None
        if sub.key in self._groups and sub in self._groups[sub.key]:
            self._evaluate(sub.key, [sub])
