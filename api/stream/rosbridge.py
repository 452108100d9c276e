"""The rosbridge v2 protocol, the subset for transforms (``/rosbridge``, ``--rosbridge-port``).

Served: ``advertise``/``unadvertise``, ``publish`` on ``/tf`` and ``/tf_static``
(``tf2_msgs/TFMessage``; ROS 2 ``sec``/``nanosec`` and ROS 1 ``secs``/``nsecs`` stamps),
``subscribe``/``unsubscribe`` on them (``throttle_rate`` in ms, ``queue_length``), and
``/joint_states`` (``sensor_msgs/JointState``): published, it moves the graph's robot
models (``set_joint_states``); subscribed, it carries each robot's joint positions when
they move. Anything else is answered with rosbridge's ``status`` message
(``level: "error"``); the connection stays open. Published messages go through the same
group committer as ``/ws`` publishes (durable before they are visible), and subscribers
read the same change hub.

Outgoing stamps carry both spellings (``sec``/``nanosec`` and ``secs``/``nsecs``), so
ROS 1 and ROS 2 clients read them unchanged.
"""

from __future__ import annotations

import asyncio
from collections import OrderedDict, deque

from pydantic import ValidationError
from starlette.websockets import WebSocket, WebSocketDisconnect

from framegraph.changes import SetEdge
from framegraph.errors import FrameGraphError, InvalidInputError
from framegraph.transform import Transform, TransformKind
from framegraph.wire import rigid_parts

from ..bodies import tf_items
from ..errors import validation_error_object
from .conn import Access, Outbox, dumps, serve_socket
from .feeds import Feed, JointFeed, ros_time
from .ws import OpMissingError, parse_message

__all__ = ["rosbridge_endpoint", "TF_TOPICS"]

TF_TOPICS = {"/tf": False, "/tf_static": True}  # topic -> static
TF_TYPES = {"tf2_msgs/TFMessage", "tf2_msgs/msg/TFMessage"}
JOINT_TOPIC = "/joint_states"
JOINT_TYPES = {"sensor_msgs/JointState", "sensor_msgs/msg/JointState"}
OPS = ("advertise", "unadvertise", "publish", "subscribe", "unsubscribe", "auth")


def _stamp_ns(change) -> int:
    ns = getattr(change, "stamp_ns", None)  # exact, once the graph keeps nanoseconds
    if ns is not None:
        return int(ns)
    return 0 if change.stamp is None else round(change.stamp * 1e9)


def transform_stamped_of(parent: str, child: str, matrix, kind, stamp_ns: int) -> dict | None:
    """A geometry_msgs/TransformStamped for a rigid edge value, else None."""
    if str(getattr(kind, "value", kind)) != TransformKind.RIGID.value:
        return None
    parts = rigid_parts(Transform(matrix, TransformKind.RIGID))
    x, y, z = parts["translation"]
    return {"header": {"stamp": ros_time(stamp_ns), "frame_id": parent},
            "child_frame_id": child,
            "transform": {"translation": {"x": x, "y": y, "z": z},
                          "rotation": parts["quaternion"]}}


class TfFeed(Feed):
    """``/tf`` or ``/tf_static``: every new edge value (``queue_length`` per edge while
    throttled)."""

    def __init__(self, conn: RosbridgeConnection, topic: str, throttle_ms: float,
                 queue_length: int):
        super().__init__(conn, topic, throttle_ms)
        self.static = TF_TOPICS[topic]
        self.queue_length = max(1, queue_length)
        self.pending: OrderedDict = OrderedDict()  # (parent, child) -> deque of stamped
        if self.static:  # tf_static is latched: the current static edges at once
            self._snapshot()

    def _snapshot(self) -> None:
        for e in self.conn.streams.graph.edges():
            if e.static is (not self.static):
                continue
            ns = getattr(e, "last_stamp_ns", None)
            if ns is None:
                ns = 0 if e.last_stamp is None else round(e.last_stamp * 1e9)
            ts = transform_stamped_of(e.parent, e.child, e.transform.matrix, e.transform.kind,
                                      ns)
            if ts is not None:
                self._queue(e.parent, e.child, ts)

    def _queue(self, parent, child, ts) -> None:
        key = (parent, child)
        q = self.pending.get(key)
        if q is None:
            q = self.pending[key] = deque(maxlen=self.queue_length if self.throttle else None)
        q.append(ts)

    def pull(self, limit: int) -> list[str]:
        hub = self.conn.streams.hub
        entries = hub.entries_after(self.cursor)
        if entries is None:  # fell behind the window: TF is lossy, send the current values
            self.cursor = hub.seq
            self.pending.clear()
            self._snapshot()
        else:
            if entries:
                self.cursor = entries[-1].seq
            for e in entries:
                c = e.change
                if isinstance(c, SetEdge) and (c.stamp is None) is self.static:
                    ts = transform_stamped_of(c.parent, c.child, c.matrix, c.kind,
                                              _stamp_ns(c))
                    if ts is not None:
                        self._queue(c.parent, c.child, ts)
        if not self.pending or not self.send_now():
            return []
        transforms = [ts for q in self.pending.values() for ts in q]
        self.pending.clear()
        return [dumps({"op": "publish", "topic": self.topic,
                       "msg": {"transforms": transforms}})]


class RosbridgeConnection:
    """One rosbridge client."""

    def __init__(self, ws: WebSocket, streams):
        self.ws = ws
        self.streams = streams
        self.settings = streams.settings
        self.access = Access(self.settings, ws.headers.get("authorization"))
        self.outbox = Outbox(ws, self.settings.stream_max_lag)
        self.feeds: dict[str, TfFeed] = {}
        self.advertised: dict[str, str | None] = {}
        self.pending = 0
        self._drained = asyncio.Event()
        self._drained.set()

    def status(self, msg_id, text: str, level: str = "error") -> None:
        out = {"op": "status", "level": level, "msg": text}
        if msg_id is not None:
            out["id"] = msg_id
        self.outbox.reply(dumps(out))

    async def receive_loop(self) -> None:
        while True:
            if self.pending >= self.settings.stream_max_pending:
                await self._drained.wait()
            message = await self.ws.receive()
            if message["type"] == "websocket.disconnect":
                raise WebSocketDisconnect(message.get("code", 1000))
            msg_id = None
            try:
                msg = parse_message(message.get("text"), OPS)
                msg_id = msg.get("id")
                self.handle(msg)
            except OpMissingError as exc:
                self.status(exc.msg_id, f"{exc.code}: {exc.message}")
            except ValidationError as exc:
                self.status(msg_id, "invalid_input: " + validation_error_object(
                    exc.errors(include_url=False))["message"])
            except FrameGraphError as exc:
                self.status(msg_id, f"{exc.code}: {exc.message}")

    def _topic(self, msg: dict, *, joint_ok: bool = False) -> str:
        topic = msg.get("topic")
        if topic in TF_TOPICS or (joint_ok and topic == JOINT_TOPIC):
            return topic
        served = ", ".join([*TF_TOPICS, JOINT_TOPIC] if joint_ok else TF_TOPICS)
        raise InvalidInputError(f"topic {topic!r} is not served here; this rosbridge serves "
                                f"{served}", field="topic")

    def _type(self, msg: dict, topic: str) -> None:
        kind = msg.get("type")
        types = JOINT_TYPES if topic == JOINT_TOPIC else TF_TYPES
        if kind is not None and kind not in types:
            raise InvalidInputError(f"topic {topic} carries {sorted(types)[0]}, not {kind!r}",
                                    field="type")

    def handle(self, msg: dict) -> None:
        op, msg_id = msg["op"], msg.get("id")
        if op == "advertise":
            topic = self._topic(msg, joint_ok=True)
            self._type(msg, topic)
            self.advertised[topic] = msg.get("type")
        elif op == "unadvertise":
            self.advertised.pop(self._topic(msg, joint_ok=True), None)
        elif op == "publish":
            self.publish(msg, msg_id)
        elif op == "subscribe":
            self.access.need(write=False)
            topic = self._topic(msg, joint_ok=True)
            self._type(msg, topic)
            throttle = msg.get("throttle_rate") or 0
            queue = msg.get("queue_length") or 0
            for name, value in (("throttle_rate", throttle), ("queue_length", queue)):
                if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
                    raise InvalidInputError(f"{name} must be a number >= 0; got {value!r}",
                                            field=name)
            feed = self.feeds.get(topic)
            if feed is None:
                feed = self.feeds[topic] = JointFeed(self, topic, float(throttle)) \
                    if topic == JOINT_TOPIC else TfFeed(self, topic, float(throttle),
                                                        int(queue))
                self.outbox.add_feed(topic, feed.pull)
            feed.ids.add(msg_id)
        elif op == "unsubscribe":
            topic = self._topic(msg, joint_ok=True)
            feed = self.feeds.get(topic)
            if feed is not None:
                feed.ids.discard(msg_id)
                if msg_id is None or not feed.ids:
                    self._drop(topic)
        elif op == "auth":
            self.access.auth(msg.get("token") or msg.get("mac"))
        else:
            raise InvalidInputError(f"op {op!r} is not served here; this rosbridge serves "
                                    f"{', '.join(OPS)} (the transform subset)", field="op")

    def publish(self, msg: dict, msg_id) -> None:
        self.access.need(write=True)
        topic = self._topic(msg, joint_ok=True)
        body = msg.get("msg")
        if not isinstance(body, dict):
            raise InvalidInputError("publish needs 'msg', the message object", field="msg")
        if topic == JOINT_TOPIC:
            fut = self._joint_states(body)
        else:
            fut = self.streams.committer.submit(tf_items(body, self.settings,
                                                         static=TF_TOPICS[topic]))
        self.pending += 1
        self._drained.clear()
        fut.add_done_callback(lambda f: self._published(msg_id, topic, f))

    def _published(self, msg_id, topic: str, fut: asyncio.Future) -> None:
        self.pending -= 1
        if self.pending < self.settings.stream_max_pending:
            self._drained.set()
        if not fut.cancelled() and fut.exception() is not None:
            exc = fut.exception()
            text = f"{exc.code}: {exc.message}" if isinstance(exc, FrameGraphError) else \
                "internal error; the service log has the details"
            self.status(msg_id, f"publish on {topic} failed: {text}")

    def _joint_states(self, body: dict) -> asyncio.Future:
        """A ``sensor_msgs/JointState``: the named joints of the loaded robots, at its
        stamp (zero or none: now), atomically (:func:`framegraph.robots.set_joint_states`),
        committed in the commit thread (not on the event loop: the commit waits for the
        disk); the future of it."""
        from framegraph import robots
        from framegraph.wire import ros_stamp

        graph = self.streams.graph
        names, positions = body.get("name"), body.get("position")
        if not isinstance(names, list) or not isinstance(positions, list) \
                or len(names) != len(positions):
            raise InvalidInputError("a JointState needs 'name' and 'position' lists of one "
                                    "length", field="msg.position")
        header = body.get("header") or {}
        ns = ros_stamp(header.get("stamp") if isinstance(header, dict) else None,
                       "msg.header.stamp")
        def apply(positions: dict, stamp) -> None:  # in the commit thread: the robots'
            if not robots.robots(graph):            # lock is held across commits there
                raise InvalidInputError("/joint_states needs a robot model: load a URDF "
                                        "first (POST /robots)", field="topic")
            robots.set_joint_states(graph, positions, stamp)

        return self.streams.committer.run(apply, dict(zip(names, positions, strict=True)),
                                          None if ns is None else ns / 1e9)

    def _drop(self, topic: str) -> None:
        feed = self.feeds.pop(topic)
        feed.close()
        self.outbox.drop(topic)

    def cleanup(self) -> None:
        for topic in list(self.feeds):
            self._drop(topic)


async def rosbridge_endpoint(ws: WebSocket) -> None:
    """``/rosbridge`` (and ``/`` on the rosbridge port)."""
    await ws.accept()
    conn = RosbridgeConnection(ws, ws.app.state.streams)
    await serve_socket(ws, conn.outbox, conn.receive_loop, conn.cleanup)
