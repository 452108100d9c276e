"""Write bodies to graph items: one parser for REST, the stream (``/ws``) and rosbridge.

``PUT /transforms`` (:class:`~framegraph_service.schemas.TransformIn`), ``POST /transforms/batch``
(:class:`~framegraph_service.schemas.TransformBatch`) and a ``tf2_msgs/TFMessage`` all become the
dict items of :meth:`~framegraph.graph.FrameGraph.set_transforms` here, so a stream message
is validated exactly as the REST body of the same form.
"""

from __future__ import annotations

import math
import re
import sys
from typing import Any

from framegraph.errors import (
    FrameGraphError,
    InvalidInputError,
    InvalidTransformError,
)
from framegraph.wire import (
    _rigid_from_rpy_floats,
    _rigid_from_unit_floats,
    tf_message_items,
    transform_from_wire,
)

from .jsonbody import values_check
from .routers._common import check_batch, stamp_value
from .schemas import FRAME_NAME_PATTERN, STAMP_MAX, TFMessage, TransformBatch, TransformIn

__all__ = ["item_of", "put_items", "batch_items", "tf_items", "publish_items"]


def item_of(t: TransformIn) -> dict:
    """The ``set_transforms`` item of one :class:`TransformIn`, with its ``role``,
    ``reparent`` and ``replace``; a ``{sec, nanosec}`` stamp stays exact."""
    body = t.model_dump(exclude={"parent", "child", "stamp", "ttl", "reparent", "role",
                                 "replace"}, exclude_none=True, exclude_unset=True)
    try:
        T = transform_from_wire(body)
    except InvalidTransformError as exc:
        if exc.details.get("field") != "transform":
            raise
        sent = ", ".join(sorted(t.model_fields_set)) or "nothing"
        raise InvalidTransformError(
            f"{exc.message.split(' (fields found')[0]}; the body has: {sent}",
            **exc.details) from None
    return {"parent": t.parent, "child": t.child, "transform": T,
            "stamp": stamp_value(t.stamp), "ttl": t.ttl, "role": t.role,
            "reparent": t.reparent, "replace": t.replace}


def put_items(body: TransformIn) -> list[dict]:
    """The one item of a ``PUT /transforms`` body."""
    return [item_of(body)]


def batch_items(body: TransformBatch, settings) -> list[dict]:
    """The items of a ``POST /transforms/batch`` body; errors name ``transforms[i]``."""
    check_batch(len(body.transforms), settings)
    items = []
    for i, t in enumerate(body.transforms):
        try:
            items.append(item_of(t))  # each item its own reparent / replace / role
        except FrameGraphError as exc:
            raise type(exc)(f"transforms[{i}]: {exc.message}", **exc.details) from None
    return items


VALUES_PER_ITEM = 64  # JSON values one transform item can need (a matrix, a stamp... ~40)


def batch_count_check(settings):
    """A :func:`~framegraph_service.jsonbody.model_body` precheck: a parsed body whose
    ``transforms`` list is longer than ``max_batch`` is refused (413) before validation
    makes an object of each item."""
    def check(body) -> None:
        if isinstance(body, dict) and isinstance(body.get("transforms"), list):
            check_batch(len(body["transforms"]), settings)
    return check


def batch_values_check(settings):
    """A :func:`~framegraph_service.jsonbody.model_body` raw check: a body with more JSON
    values than ``max_batch`` items can hold (:data:`VALUES_PER_ITEM` each) is refused
    (413) before it is parsed, so the memory parsing takes is bounded by ``max_batch``,
    not by the body's size."""
    return values_check(settings.max_batch * VALUES_PER_ITEM + 16,
                        f"a batch of at most {settings.max_batch} transforms",
                        "; send at most max_batch transforms per request (setting "
                        "max_batch), or a bigger batch in parts (/transforms/uploads)",
                        limit="max_batch", maximum=settings.max_batch)


def tf_items(msg: dict | TFMessage, settings, *, static: bool) -> list[dict]:
    """The items of a ``tf2_msgs/TFMessage``: ROS frames have one parent, so each
    re-parents its child (as tf2 does); ``static`` (``/tf_static``) ignores stamps."""
    if not isinstance(msg, TFMessage):
        msg = TFMessage.model_validate(msg)
    check_batch(len(msg.transforms), settings)
    # exact stamps: sec * 10^9 + nanosec, no float
    return [{**item, "reparent": True}
            for item in tf_message_items(msg.model_dump(), static=static)]


_NAME = re.compile(FRAME_NAME_PATTERN)
_PLAIN_KEYS = frozenset(("parent", "child", "translation", "rotation", "stamp"))
_XYZW = frozenset("xyzw")


_FLOAT_MAX = sys.float_info.max


def _num(v) -> bool:
    """A finite float, or an int a float can hold (math.isfinite of a 400-digit int
    would raise OverflowError: such a number is left to the full path's error)."""
    if type(v) is float:
        return math.isfinite(v)
    return type(v) is int and -_FLOAT_MAX <= v <= _FLOAT_MAX


def _plain_item(raw) -> dict | None:
    """The item of the commonest stream bodies, without pydantic: ``{parent, child,
    translation?, rotation: {quaternion: {x, y, z, w}} or {rpy: [r, p, y]}, stamp?}`` with
    finite numbers, valid names and a unit quaternion (radians for ``rpy``). Anything
    else (or anything wrong) is None, and the caller
    takes the full path, which gives the REST errors; what this accepts, that path accepts
    and turns into the same item (tests/test_stream_bodies.py)."""
    if type(raw) is not dict or not raw.keys() <= _PLAIN_KEYS:
        return None
    parent, child = raw.get("parent"), raw.get("child")
    if type(parent) is not str or type(child) is not str or len(parent) > 256 \
            or len(child) > 256 or not _NAME.fullmatch(parent) or not _NAME.fullmatch(child):
        return None
    rot, t, stamp = raw.get("rotation"), raw.get("translation"), raw.get("stamp")
    if type(rot) is not dict or len(rot) != 1:
        return None
    if t is not None and (type(t) is not list or len(t) != 3 or not all(map(_num, t))):
        return None
    if stamp is not None and not (_num(stamp) and -STAMP_MAX <= stamp <= STAMP_MAX):
        return None
    # what transform_from_wire does with this body, without its checks of the body's
    # form (done here): the quaternion formula, or None (e.g. not a unit quaternion: the
    # full path says so)
    tx, ty, tz = (0.0, 0.0, 0.0) if t is None else t
    if type(q := rot.get("quaternion")) is dict:
        if q.keys() != _XYZW or not all(map(_num, q.values())):
            return None
        T = _rigid_from_unit_floats(float(q["x"]), float(q["y"]), float(q["z"]),
                                    float(q["w"]), float(tx), float(ty), float(tz))
    elif type(rpy := rot.get("rpy")) is list:
        if len(rpy) != 3 or not all(map(_num, rpy)):
            return None
        T = _rigid_from_rpy_floats(rpy, (tx, ty, tz), False)
    else:
        return None
    if T is None:
        return None
    return {"parent": parent, "child": child, "transform": T,
            "stamp": None if stamp is None else float(stamp), "ttl": None, "role": None,
            "reparent": False, "replace": False}


def _plain_items(body: dict[str, Any], settings) -> list[dict] | None:
    """:func:`publish_items` of a plain body (see :func:`_plain_item`), or None."""
    if "transforms" not in body:
        item = _plain_item(body)
        return None if item is None else [item]
    raws = body["transforms"]
    if len(body) != 1 or type(raws) is not list or len(raws) > settings.max_batch:
        return None
    items = []
    for raw in raws:
        item = _plain_item(raw)
        if item is None:
            return None
        items.append(item)
    return items


def publish_items(body: dict[str, Any], settings) -> list[dict]:
    """The items of a stream ``publish`` message body (the message without ``op``/``id``).

    The body is either form of the REST writes: a ``PUT /transforms`` body (one edge), a
    ``POST /transforms/batch`` body (``{"transforms": [...]}``), or the first wrapped as
    ``{"transform": {...}}``. Raises :class:`~pydantic.ValidationError` (answered as
    ``invalid_input`` by :func:`framegraph_service.errors.validation_error_object`) or a library
    error. The commonest bodies (quaternion or rpy, translation, stamp) skip pydantic
    (:func:`_plain_item`): a 6-joint arm at 1 kHz is 6,000 items a second.
    """
    items = _plain_items(body, settings)
    if items is not None:
        return items
    if "transforms" in body:
        return batch_items(TransformBatch.model_validate(body), settings)
    if "transform" in body and "parent" not in body:
        if set(body) != {"transform"}:
            extra = sorted(set(body) - {"transform"})
            raise InvalidInputError(f"a publish with 'transform' takes no other fields; got "
                                    f"{extra}", field=extra[0])
        inner = body["transform"]
        if not isinstance(inner, dict):
            raise InvalidInputError("'transform' must be a PUT /transforms body (an object)",
                                    field="transform")
        return put_items(TransformIn.model_validate(inner))
    if not body:
        raise InvalidInputError("publish needs a PUT /transforms body (parent, child, ...) or a "
                                "POST /transforms/batch body (transforms)", field="transforms")
    return put_items(TransformIn.model_validate(body))


