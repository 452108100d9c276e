"""Write bodies to graph items: one parser for REST, the stream (``/ws``) and rosbridge.

``PUT /transforms`` (:class:`~api.schemas.TransformIn`), ``POST /transforms/batch``
(:class:`~api.schemas.TransformBatch`) and a ``tf2_msgs/TFMessage`` all become the dict
items of :meth:`~framegraph.graph.FrameGraph.set_transforms` here, so a stream message
is validated exactly as the REST body of the same form.
"""

from __future__ import annotations

from typing import Any

from framegraph.errors import FrameGraphError, InvalidInputError
from framegraph.wire import tf_message_items, transform_from_wire

from .routers._common import check_batch
from .schemas import TFMessage, TransformBatch, TransformIn

__all__ = ["item_of", "put_items", "batch_items", "tf_items", "publish_items"]


def item_of(t: TransformIn) -> dict:
    """The ``set_transforms`` item of one :class:`TransformIn` (without its reparent flag)."""
    body = t.model_dump(exclude={"parent", "child", "stamp", "ttl", "reparent"},
                        exclude_none=True)
    return {"parent": t.parent, "child": t.child, "transform": transform_from_wire(body),
            "stamp": t.stamp, "ttl": t.ttl}


def put_items(body: TransformIn) -> list[dict]:
    """The one item of a ``PUT /transforms`` body, carrying the body's ``reparent``."""
    return [{**item_of(body), "reparent": body.reparent}]


def batch_items(body: TransformBatch, settings) -> list[dict]:
    """The items of a ``POST /transforms/batch`` body; errors name ``transforms[i]``."""
    check_batch(len(body.transforms), settings)
    items = []
    for i, t in enumerate(body.transforms):
        try:
            items.append({**item_of(t), "reparent": t.reparent})  # each item its own flag
        except FrameGraphError as exc:
            raise type(exc)(f"transforms[{i}]: {exc.message}", **exc.details) from None
    return items


def tf_items(msg: dict | TFMessage, settings, *, static: bool) -> list[dict]:
    """The items of a ``tf2_msgs/TFMessage``: ROS frames have one parent, so each
    re-parents its child (as tf2 does); ``static`` (``/tf_static``) ignores stamps."""
    if not isinstance(msg, TFMessage):
        msg = TFMessage.model_validate(msg)
    check_batch(len(msg.transforms), settings)
    items = [{"parent": p, "child": c, "transform": T, "stamp": s, "reparent": True}
             for p, c, T, s in tf_message_items(msg.model_dump(), static=static)]
    if not static and _GRAPH_TAKES_STAMP_NS:  # exact: sec * 10^9 + nanosec, no float
        for item, ts in zip(items, msg.transforms, strict=True):
            st = ts.header.stamp
            sec = st.sec if st.sec is not None else (st.secs or 0)
            nsec = st.nanosec if st.nanosec is not None else (st.nsecs or 0)
            del item["stamp"]
            item["stamp_ns"] = int(sec) * 1_000_000_000 + int(nsec)
    return items


def _takes_stamp_ns() -> bool:
    import inspect

    from framegraph.graph import FrameGraph

    return "stamp_ns" in inspect.signature(FrameGraph.set_transform).parameters


# the lead's graph rewrite adds integer-nanosecond stamps; until then stamps are seconds
_GRAPH_TAKES_STAMP_NS = _takes_stamp_ns()


def publish_items(body: dict[str, Any], settings) -> list[dict]:
    """The items of a stream ``publish`` message body (the message without ``op``/``id``).

    The body is either form of the REST writes: a ``PUT /transforms`` body (one edge), a
    ``POST /transforms/batch`` body (``{"transforms": [...]}``), or the first wrapped as
    ``{"transform": {...}}``. Raises :class:`~pydantic.ValidationError` (answered as
    ``invalid_input`` by :func:`api.errors.validation_error_object`) or a library error.
    """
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


